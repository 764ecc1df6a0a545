# Example warehouse for docs/maps.md: 20 m x 15 m, racks on the left, one wall with two
# doors, packing tables and a closed office on the right. Nav2 map_server format.
image: warehouse.pgm
mode: trinary
resolution: 0.05
origin: [-0.5, -0.5, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
