# Example hospital ward for docs/maps.md: 24 m x 12 m, a corridor (y 5-7 m) between two rows
# of six 4 m rooms, each with a bed and a 1 m door at its own offset; the fifth room above
# the corridor has no door (free inside, reachable from nowhere); a trolley in the corridor.
# Nav2 map_server format, drawn cell by cell.
image: hospital.pgm
mode: trinary
resolution: 0.05
origin: [-0.5, -0.5, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
