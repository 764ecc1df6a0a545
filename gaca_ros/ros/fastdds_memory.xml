<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of gaca_ros fleet processes (gaca_ros/ros/memory.py): readers free a
     sample's payload when it is taken (DYNAMIC), so one oversized message does not stay
     resident in the reader's payload pool for the life of the process. Writers keep what
     rmw_fastrtps sets without XML (preallocated with realloc, synchronous publication). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_reader profile_name="gaca_reader" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
  </data_reader>
  <data_writer profile_name="gaca_writer" is_default_profile="true">
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    <qos>
      <publishMode>
        <kind>SYNCHRONOUS</kind>
      </publishMode>
    </qos>
  </data_writer>
</profiles>
