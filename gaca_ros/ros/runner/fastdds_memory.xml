<?xml version="1.0" encoding="UTF-8" ?>
<!-- Fast DDS profile of gaca_ros fleet processes (gaca_ros/ros/runner/memory.py), read with
     RMW_FASTRTPS_USE_QOS_FROM_XML=1: readers free a sample's payload when it is taken
     (DYNAMIC), so one oversized message does not stay resident in the reader's payload pool
     for the life of the process. Everything else is what rmw_fastrtps sets when it reads no
     XML: writers preallocated with realloc and synchronous, data sharing off, discovery
     histories preallocated with realloc (discovery messages may exceed 5000 bytes). -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="gaca_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <readerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</readerHistoryMemoryPolicy>
        <writerHistoryMemoryPolicy>PREALLOCATED_WITH_REALLOC</writerHistoryMemoryPolicy>
      </builtin>
    </rtps>
  </participant>
  <data_reader profile_name="gaca_reader" is_default_profile="true">
    <historyMemoryPolicy>DYNAMIC</historyMemoryPolicy>
    <qos>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
  </data_reader>
  <data_writer profile_name="gaca_writer" is_default_profile="true">
    <historyMemoryPolicy>PREALLOCATED_WITH_REALLOC</historyMemoryPolicy>
    <qos>
      <publishMode>
        <kind>SYNCHRONOUS</kind>
      </publishMode>
      <data_sharing>
        <kind>OFF</kind>
      </data_sharing>
    </qos>
  </data_writer>
</profiles>
