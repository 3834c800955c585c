# Coordinated sweep (scenario 2) around a T-shaped concrete column in an open 12 m x 12 m hall.
# Both robots carry a 15 dBi grid antenna (21 degree beam) on a servo. For each angle theta (the
# direction of the TX->RX link) they stand on two parallel lines on opposite sides of the column,
# 1.5 m clear of it, and step 0.2 m together; the servos keep the antennas facing each other.
campaign: sweep-t-column
description: see-through sweep of a T-shaped column at 0, 45, 90 and 135 degrees
frequency_mhz: 2437

floor_plan:
  name: t-column-hall
  bounds_m: [0.0, 0.0, 12.0, 12.0]
  obstacles:
    - name: t-column          # bar 2.0 m x 0.5 m on top of a 0.5 m x 1.5 m stem
      polygon: [[5.0, 7.0], [7.0, 7.0], [7.0, 6.5], [6.25, 6.5], [6.25, 5.0], [5.75, 5.0],
                [5.75, 6.5], [5.0, 6.5]]
      attenuation_db_per_m: 25.0

robots:
  tx1:
    role: tx
    base: {url: "socket://192.168.1.21:8101"}
    servo: {url: "/dev/ttyACM0?baud=57600", mount_yaw_deg: 90}   # horn mounted sideways
    antenna: {type: grid, gain_dbi: 15.0, beamwidth_deg: 21.0, height_m: 0.5}
    start_pose: {x_m: 2.5, y_m: 6.0, heading_deg: 90.0}
    calibration: ../calibration/example-robot.yaml
  rx1:
    role: rx
    base: {url: "socket://192.168.1.22:8101"}
    servo: {url: "/dev/ttyACM0?baud=57600", mount_yaw_deg: 90}   # horn mounted sideways
    rssi: {source: serial, url: "/dev/ttyUSB1?baud=115200"}
    antenna: {type: grid, gain_dbi: 15.0, beamwidth_deg: 21.0, height_m: 0.5}
    start_pose: {x_m: 9.5, y_m: 6.0, heading_deg: 90.0}

measurement:
  mode: stop
  packets_per_stop: 10     # RSSI samples recorded at each step
  dwell_s: 0.5             # settle time after both robots have stopped and aligned
  sample_rate_hz: 20

sim:
  seed: 2
  channel:
    beta_dbm: -40.0
    eta: 2.2
    shadowing: {sigma_db: 1.0, xc_m: 2.0}
    fading: {nakagami_m: 8.0}

plan:
  kind: sweep
  structure_m: [5.0, 5.0, 7.0, 7.0]    # bounding box of the column
  angles_deg: [0, 45, 90, 135]
  step_m: 0.2
  standoff_m: 1.5
  speed_m_s: 0.4
