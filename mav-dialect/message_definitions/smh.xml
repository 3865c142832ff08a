<?xml version="1.0"?>
<!--
  SMH dialect: the project's own messages and command on top of common.xml.

  Ids were chosen to collide with nothing in common.xml, ardupilotmega.xml (and the vendor
  files it includes) nor any other definition file shipped with the mavlink 0.21.0 crate:
  messages 52800-52802 (csAirLink uses 52000-52001, marsh 52501-52505, stemstudios
  52600-52601), command 31100 (common's user commands end at 31014, CAN_FORWARD is 32000).
  mav-dialect/tests/ids.rs checks this against the XML files at test time.

  Frames: "paper" quantities are in the paper's z-up frame; MAVLink-facing quantities
  (command targets) are LOCAL_NED.
-->
<mavlink>
  <include>common.xml</include>
  <enums>
    <enum name="SMH_LIMIT_FLAGS" bitmask="true">
      <description>Limits / protections active in the SMH controller during the last control step.</description>
      <entry value="1" name="SMH_LIMIT_FLAGS_THRUST">
        <description>Thrust T1 saturated at its lower or upper bound.</description>
      </entry>
      <entry value="2" name="SMH_LIMIT_FLAGS_TILT">
        <description>Commanded tilt (roll/pitch reference) clamped at the tilt limit.</description>
      </entry>
      <entry value="4" name="SMH_LIMIT_FLAGS_LX">
        <description>Moving-mass position l_x saturated at its travel limit.</description>
      </entry>
      <entry value="8" name="SMH_LIMIT_FLAGS_LY">
        <description>Moving-mass position l_y saturated at its travel limit.</description>
      </entry>
      <entry value="16" name="SMH_LIMIT_FLAGS_YAW_TORQUE">
        <description>Yaw torque M_psi saturated.</description>
      </entry>
      <entry value="32" name="SMH_LIMIT_FLAGS_ANTI_WINDUP">
        <description>Anti-windup active: the robust-loop integrator is held or bled off.</description>
      </entry>
      <entry value="64" name="SMH_LIMIT_FLAGS_INPUT_FAULT">
        <description>A controller input (state or setpoint) was non-finite or out of range and was rejected.</description>
      </entry>
      <entry value="16384" name="SMH_LIMIT_FLAGS_HIL_REPLY">
        <description>Not a limit: this SMH_ACTUATORS is the lockstep reply to SMH_HIL_STATE (hardware in the loop), not the telemetry stream.</description>
      </entry>
      <entry value="32768" name="SMH_LIMIT_FLAGS_MOTORS_OFF">
        <description>Rotor off (disarmed): the applied command is idle. Set in the hardware-in-the-loop reply (SMH_ACTUATORS answering SMH_HIL_STATE).</description>
      </entry>
    </enum>
    <enum name="SMH_HIL_SENSORS_FLAGS" bitmask="true">
      <description>The readings an SMH_HIL_SENSORS carries besides its IMU samples.</description>
      <entry value="1" name="SMH_HIL_SENSORS_FLAGS_MOCAP">
        <description>mocap_pos, mocap_yaw and their sigmas hold a motion-capture fix taken mocap_age_us before time_usec.</description>
      </entry>
      <entry value="2" name="SMH_HIL_SENSORS_FLAGS_MAG">
        <description>mag holds a magnetometer sample taken mag_age_us before time_usec.</description>
      </entry>
      <entry value="4" name="SMH_HIL_SENSORS_FLAGS_BARO">
        <description>pressure_alt holds a barometer sample taken baro_age_us before time_usec.</description>
      </entry>
      <entry value="8" name="SMH_HIL_SENSORS_FLAGS_BATTERY">
        <description>battery_voltage and battery_current hold the power module's sample at time_usec.</description>
      </entry>
    </enum>
    <enum name="SMH_DECOUPLING_MODE">
      <description>Decoupling used by the SMH controller.</description>
      <entry value="0" name="SMH_DECOUPLING_MODE_PAPER">
        <description>Decoupling as in the paper.</description>
      </entry>
      <entry value="1" name="SMH_DECOUPLING_MODE_BODY">
        <description>Body-frame decoupling.</description>
      </entry>
    </enum>
    <enum name="SMH_TRAJECTORY">
      <description>Built-in trajectories of the SMH flight controller.</description>
      <entry value="0" name="SMH_TRAJECTORY_NONE">
        <description>No built-in trajectory active.</description>
      </entry>
      <entry value="1" name="SMH_TRAJECTORY_HELIX">
        <description>Helix: the paper's scenario B curve.</description>
      </entry>
      <entry value="2" name="SMH_TRAJECTORY_REST_TO_REST">
        <description>Rest-to-rest quintic from the current hover to a target point.</description>
      </entry>
    </enum>
    <enum name="MAV_CMD">
      <entry value="31100" name="MAV_CMD_SMH_FLY_TRAJECTORY" hasLocation="false" isDestination="false">
        <description>Fly one of the SMH built-in trajectories, starting from the current hover. Acknowledged with COMMAND_ACK (ACCEPTED when the trajectory has started). MAV_CMD_NAV_LAND or a mode change aborts it. Progress is reported in SMH_CONTROLLER (traj_id, traj_progress).</description>
        <param index="1" label="Trajectory" enum="SMH_TRAJECTORY">Trajectory to fly [SMH_TRAJECTORY]: 1 = helix (the paper's scenario B curve), 2 = rest-to-rest quintic.</param>
        <param index="2" label="Duration" units="s" minValue="0">Duration of the rest-to-rest trajectory [s]. NaN or 0: default 10 s. Ignored by the helix.</param>
        <param index="3" reserved="true" default="NaN"/>
        <param index="4" label="Yaw" units="rad">Final yaw [rad, NED]. NaN: keep the current yaw.</param>
        <param index="5" label="X" units="m">Rest-to-rest target x [m, LOCAL_NED].</param>
        <param index="6" label="Y" units="m">Rest-to-rest target y [m, LOCAL_NED].</param>
        <param index="7" label="Z" units="m">Rest-to-rest target z [m, LOCAL_NED] (negative is up).</param>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="52800" name="SMH_ACTUATORS">
      <description>SMH actuator commands: what the controller commanded and what was applied after saturation.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot) [ms].</field>
      <field type="float" name="t1_cmd">Main rotor thrust T1 commanded [N].</field>
      <field type="float" name="t1">Main rotor thrust T1 applied (after saturation) [N].</field>
      <field type="float" name="l_x_cmd" units="m">Moving-mass position l_x commanded [m].</field>
      <field type="float" name="l_x" units="m">Moving-mass position l_x applied [m].</field>
      <field type="float" name="l_y_cmd" units="m">Moving-mass position l_y commanded [m].</field>
      <field type="float" name="l_y" units="m">Moving-mass position l_y applied [m].</field>
      <field type="float" name="m_psi_cmd">Yaw torque M_psi commanded [N m].</field>
      <field type="float" name="m_psi">Yaw torque M_psi applied [N m].</field>
      <field type="uint16_t" name="limits" enum="SMH_LIMIT_FLAGS" display="bitmask">Limits active in this step [SMH_LIMIT_FLAGS bitmask, no unit].</field>
    </message>
    <message id="52801" name="SMH_CONTROLLER">
      <description>SMH controller internals: robust-loop state, tracking error, attitude references and trajectory progress.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot) [ms].</field>
      <field type="float[6]" name="zeta">Robust-loop integrator state, paper z-up coordinates: [0..2] x, y, z [m*s], [3..5] phi, theta, psi [rad*s].</field>
      <field type="float[6]" name="error">Tracking error q - q*, paper z-up coordinates: [0..2] x, y, z [m], [3..5] phi, theta, psi [rad].</field>
      <field type="float" name="phi_ref" units="rad">Roll reference [rad] (paper z-up frame).</field>
      <field type="float" name="theta_ref" units="rad">Pitch reference [rad] (paper z-up frame).</field>
      <field type="float" name="psi_ref" units="rad">Yaw reference [rad] (paper z-up frame).</field>
      <field type="uint8_t" name="robust">Robust loop enabled: 0 off, 1 on [boolean, no unit].</field>
      <field type="uint8_t" name="decoupling" enum="SMH_DECOUPLING_MODE">Decoupling mode [SMH_DECOUPLING_MODE, no unit].</field>
      <field type="uint8_t" name="traj_id" enum="SMH_TRAJECTORY">Built-in trajectory being flown [SMH_TRAJECTORY, no unit]; NONE when none.</field>
      <field type="float" name="traj_progress">Fraction of the built-in trajectory flown [0..1, no unit]; 0 when none.</field>
    </message>
    <message id="52802" name="SMH_HIL_STATE">
      <description>Hardware-in-the-loop: the simulator's true vehicle state in the paper's z-up frame, sent once per controller tick. The flight controller runs one lockstep tick at time_usec with this state and answers with SMH_ACTUATORS (time_boot_ms = time_usec / 1000). Unlike HIL_STATE_QUATERNION the fields are not quantised: the controller sees the same f32 state as in SITL.</description>
      <field type="uint64_t" name="time_usec" units="us">Simulated time of this tick [us].</field>
      <field type="float[3]" name="pos">Position x, y, z [m] (paper frame: North, West, Up).</field>
      <field type="float[3]" name="vel">Velocity [m/s] (paper frame).</field>
      <field type="float[3]" name="eta">Euler angles phi, theta, psi [rad] (paper frame, ZYX).</field>
      <field type="float[3]" name="eta_dot">Euler-angle rates [rad/s] (paper frame).</field>
      <field type="float[2]" name="servo">Measured moving-mass positions l_x, l_y [m]; NaN when not measured.</field>
    </message>
    <message id="52803" name="SMH_HIL_SENSORS">
      <description>Hardware-in-the-loop on the vehicle's estimator: one controller tick's sensor samples in one frame, in place of the HIL_SENSORs (one per IMU sample, and one each for the magnetometer and the barometer) and the ATT_POS_MOCAP a PX4 simulator sends (497 B a tick with five IMU samples and a motion-capture fix, 146 B here: an emulated UART takes the bytes one at a time). The IMU samples are whole counts of the sensor's resolution, as a 16-bit IMU outputs them; the other readings (motion capture, magnetometer, barometer, the power module) are present as flags says, each stamped by its age (the power module's is time_usec). The last IMU sample, stamped time_usec, ends the tick as a HIL_SENSOR stamped on a tick boundary does; it is taken after the other readings. HIL_SENSOR, ATT_POS_MOCAP and HIL_GPS stay accepted.</description>
      <field type="uint64_t" name="time_usec" units="us">Time of the last IMU sample, the tick's time [us] (the vehicle's lockstep clock).</field>
      <field type="float" name="gyro_lsb" units="rad/s">Angular rate of one gyro count [rad/s].</field>
      <field type="float" name="accel_lsb" units="m/s/s">Specific force of one accelerometer count [m/s/s].</field>
      <field type="float[3]" name="mocap_pos" units="m">Motion-capture position, local NED [m] (flag MOCAP).</field>
      <field type="float" name="mocap_yaw" units="rad">Motion-capture yaw, NED (clockwise from North) [rad].</field>
      <field type="float" name="mocap_pos_sigma" units="m">1-sigma of each motion-capture position axis [m].</field>
      <field type="float" name="mocap_yaw_sigma" units="rad">1-sigma of the motion-capture yaw [rad].</field>
      <field type="float[3]" name="mag" units="gauss">Magnetic field, body FRD [gauss] (flag MAG).</field>
      <field type="float" name="pressure_alt" units="m">Altitude from the barometer [m], as HIL_SENSOR's pressure_alt (flag BARO).</field>
      <field type="float" name="battery_voltage" units="V">Flight battery voltage [V] (flag BATTERY).</field>
      <field type="float" name="battery_current" units="A">Flight battery current [A], positive discharging (flag BATTERY).</field>
      <field type="int16_t[15]" name="gyro">Gyro counts, body FRD x, y, z of each IMU sample, oldest first.</field>
      <field type="int16_t[15]" name="accel">Accelerometer counts, body FRD x, y, z of each IMU sample, oldest first.</field>
      <field type="uint16_t" name="period_us" units="us">Time between two IMU samples [us].</field>
      <field type="uint16_t" name="mocap_age_us" units="us">How long before time_usec the motion-capture fix was taken [us].</field>
      <field type="uint16_t" name="mag_age_us" units="us">How long before time_usec the magnetometer sample was taken [us].</field>
      <field type="uint16_t" name="baro_age_us" units="us">How long before time_usec the barometer sample was taken [us].</field>
      <field type="uint8_t" name="count">IMU samples in gyro and accel (1-5).</field>
      <field type="uint8_t" name="flags" enum="SMH_HIL_SENSORS_FLAGS" display="bitmask">Readings present besides the IMU samples.</field>
    </message>
  </messages>
</mavlink>
