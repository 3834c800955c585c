# A small route survey for `make demo`: one room with a brick partition, a fixed transmitter,
# six routes driven by one receiver robot. Runs in well under two minutes with --sim.
campaign: demo
description: six short routes in a 10 m x 8 m room with a partition
frequency_mhz: 2437

floor_plan:
  name: demo-room
  bounds_m: [0.0, 0.0, 10.0, 8.0]
  walls:
    - {points: [[5.0, 0.0], [5.0, 4.5]], thickness_m: 0.15, attenuation_db_per_m: 40.0, material: brick}

transmitter:
  id: ap1
  position_m: [1.0, 1.0]
  antenna: {type: omni, gain_dbi: 2.0, height_m: 1.5}

robots:
  rx1:
    role: rx
    base: {url: "socket://127.0.0.1:8101"}
    rssi: {source: serial, url: "/dev/ttyUSB1?baud=115200"}
    antenna: {type: omni, gain_dbi: 2.0, height_m: 0.27}
    start_pose: {x_m: 1.5, y_m: 2.0, heading_deg: 0.0}

measurement: {mode: continuous, spacing_wavelengths: 0.25, sample_rate_hz: 20}

sim:
  seed: 4
  channel: {beta_dbm: -40.0, eta: 3.0, shadowing: {sigma_db: 4.0, xc_m: 2.0}, fading: {nakagami_m: 1.5}}

plan:
  kind: survey
  speed_m_s: 0.5
  routes:
    - {name: r1, points_m: [[1.5, 2.0], [4.2, 2.0]]}
    - {name: r2, points_m: [[4.2, 3.5], [1.5, 3.5], [1.5, 6.0]]}
    - {name: r3, points_m: [[2.0, 7.0], [8.5, 7.0]]}
    - {name: r4, points_m: [[8.5, 6.0], [8.5, 1.0]]}
    - {name: r5, points_m: [[7.0, 1.0], [5.8, 1.0], [5.8, 5.5]]}
    - {name: r6, points_m: [[4.0, 5.5], [9.0, 5.5]]}
