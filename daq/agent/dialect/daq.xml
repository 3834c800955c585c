<?xml version="1.0"?>
<!-- The daq robot-agent dialect: common.xml plus the few messages and commands that have no
     standard equivalent (go-to a map pose, antenna azimuth, a measurement step and its samples).
     Message ids 52500-52509 and command ids 52600-52609 are reserved for it. -->
<mavlink>
  <include>common.xml</include>
  <version>3</version>
  <dialect>52</dialect>
  <enums>
    <enum name="MAV_CMD">
      <entry value="52600" name="MAV_CMD_DAQ_GOTO" hasLocation="false" isDestination="true">
        <description>Drive to a pose in the campaign map frame (x east, y north, heading CCW from +x) on fused odometry. Acknowledged IN_PROGRESS at once, then ACCEPTED when reached or FAILED.</description>
        <param index="1" label="x" units="m">Target x in the map frame.</param>
        <param index="2" label="y" units="m">Target y in the map frame.</param>
        <param index="3" label="heading" units="deg">Final heading, CCW from +x; NaN keeps the arrival heading.</param>
        <param index="4" label="speed" units="m/s">Cruise speed; 0 uses the agent's default.</param>
        <param index="5" label="step">Campaign step number this move belongs to (for logs).</param>
        <param index="6">Reserved (0)</param>
        <param index="7">Reserved (0)</param>
      </entry>
      <entry value="52601" name="MAV_CMD_DAQ_ANTENNA" hasLocation="false" isDestination="false">
        <description>Turn the antenna servo to an azimuth relative to the robot body; ACCEPTED once settled, DENIED outside the servo travel.</description>
        <param index="1" label="azimuth" units="deg">Antenna azimuth relative to the robot's forward axis, CCW positive.</param>
        <param index="2">Reserved (0)</param>
        <param index="3">Reserved (0)</param>
        <param index="4">Reserved (0)</param>
        <param index="5">Reserved (0)</param>
        <param index="6">Reserved (0)</param>
        <param index="7">Reserved (0)</param>
      </entry>
      <entry value="52602" name="MAV_CMD_DAQ_MEASURE" hasLocation="false" isDestination="false">
        <description>Take one measurement step: collect RSSI samples for a packet count or a dwell time, streaming DAQ_RSSI_SAMPLE, then DAQ_STEP_STATUS DONE. Acknowledged IN_PROGRESS, then ACCEPTED.</description>
        <param index="1" label="step">Campaign step number.</param>
        <param index="2" label="packets">Number of samples to collect (0: dwell only).</param>
        <param index="3" label="dwell" units="s">Maximum dwell time.</param>
        <param index="4">Reserved (0)</param>
        <param index="5">Reserved (0)</param>
        <param index="6">Reserved (0)</param>
        <param index="7">Reserved (0)</param>
      </entry>
    </enum>
    <enum name="DAQ_STEP_STATE">
      <entry value="0" name="DAQ_STEP_STATE_STARTED"><description>Measurement started.</description></entry>
      <entry value="1" name="DAQ_STEP_STATE_DONE"><description>All samples of the step were sent.</description></entry>
      <entry value="2" name="DAQ_STEP_STATE_FAILED"><description>The step could not be completed.</description></entry>
    </enum>
  </enums>
  <messages>
    <message id="52500" name="DAQ_RSSI_SAMPLE">
      <description>One received-signal-strength sample taken by the robot during a measurement step.</description>
      <field type="uint64_t" name="time_usec" units="us">Sample time (UNIX epoch).</field>
      <field type="uint32_t" name="step">Campaign step number.</field>
      <field type="uint32_t" name="seq">Beacon sequence number of the packet (UINT32_MAX: unknown).</field>
      <field type="int32_t" name="x_mm" units="mm">Robot x in the map frame when the sample was taken (INT32_MAX: unknown).</field>
      <field type="int32_t" name="y_mm" units="mm">Robot y in the map frame (INT32_MAX: unknown).</field>
      <field type="int16_t" name="heading_cdeg" units="cdeg">Robot heading, CCW from +x.</field>
      <field type="int16_t" name="rssi_cdbm" units="cdBm">Received signal strength (INT16_MAX: no signal field).</field>
      <field type="int16_t" name="noise_cdbm" units="cdBm">Noise floor (INT16_MAX: unknown).</field>
      <field type="uint16_t" name="tx_id">Transmitter id.</field>
      <field type="uint16_t" name="channel_mhz" units="MHz">Channel centre frequency (0: unknown).</field>
      <field type="int16_t" name="antenna_cdeg" units="cdeg">Antenna azimuth relative to the body.</field>
    </message>
    <message id="52501" name="DAQ_STEP_STATUS">
      <description>State of a measurement step on the robot.</description>
      <field type="uint32_t" name="step">Campaign step number.</field>
      <field type="uint8_t" name="state" enum="DAQ_STEP_STATE">Step state.</field>
      <field type="uint32_t" name="samples">Samples sent for this step so far.</field>
    </message>
  </messages>
</mavlink>
