# Route survey (scenario 1) through a synthetic basement: 40 m x 20 m, an east-west corridor
# (y 8..12 m) between two rows of four rooms. Concrete corridor walls with doorways, lighter
# partitions between rooms. The transmitter (WLAN router, omni at 1.5 m) stands at
# "location 1", the west end of the corridor; the receiver robot (omni at 0.27 m) drives
# 70 routes: corridor lanes, room lanes and doorway crossings.
campaign: basement-survey
description: 70-route survey of a synthetic basement, transmitter at location 1
frequency_mhz: 2437            # WLAN channel 6; wavelength 0.123 m

floor_plan:
  name: basement
  bounds_m: [0.0, 0.0, 40.0, 20.0]
  walls:
    - {points: [[0, 8.0], [4, 8.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[6, 8.0], [14, 8.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[16, 8.0], [24, 8.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[26, 8.0], [34, 8.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[36, 8.0], [40, 8.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[0, 12.0], [4, 12.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[6, 12.0], [14, 12.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[16, 12.0], [24, 12.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[26, 12.0], [34, 12.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[36, 12.0], [40, 12.0]], thickness_m: 0.25, attenuation_db_per_m: 40.0, material: concrete}
    - {points: [[10.0, 0], [10.0, 8]], thickness_m: 0.12, attenuation_db_per_m: 30.0, material: brick}
    - {points: [[10.0, 12], [10.0, 20]], thickness_m: 0.12, attenuation_db_per_m: 30.0, material: brick}
    - {points: [[20.0, 0], [20.0, 8]], thickness_m: 0.12, attenuation_db_per_m: 30.0, material: brick}
    - {points: [[20.0, 12], [20.0, 20]], thickness_m: 0.12, attenuation_db_per_m: 30.0, material: brick}
    - {points: [[30.0, 0], [30.0, 8]], thickness_m: 0.12, attenuation_db_per_m: 30.0, material: brick}
    - {points: [[30.0, 12], [30.0, 20]], thickness_m: 0.12, attenuation_db_per_m: 30.0, material: brick}
  obstacles:
    - {name: column1, polygon: [[8.7, 1.2], [9.3, 1.2], [9.3, 1.8], [8.7, 1.8]], attenuation_db_per_m: 60.0}
    - {name: column2, polygon: [[28.7, 18.2], [29.3, 18.2], [29.3, 18.8], [28.7, 18.8]], attenuation_db_per_m: 60.0}

transmitter:
  id: location1
  position_m: [2.0, 10.0]
  tx_power_dbm: 20.0
  antenna: {type: omni, gain_dbi: 2.0, height_m: 1.5}

robots:
  rx1:
    role: rx
    base: {url: "socket://192.168.1.21:8101"}     # the robot's serial bridge; --sim replaces it
    rssi: {source: serial, url: "/dev/ttyUSB1?baud=115200"}
    antenna: {type: omni, gain_dbi: 2.0, height_m: 0.27}
    start_pose: {x_m: 3.0, y_m: 9.0, heading_deg: 0.0}

measurement:
  mode: continuous
  spacing_wavelengths: 0.25     # <= lambda/4 between samples: resolves small-scale fading
  sample_rate_hz: 20

suspenders: {low_battery_v: 11.0, resume_battery_v: 11.5, link_timeout_s: 3.0, max_suspend_s: 60.0}

sim:
  seed: 1
  # a 20 dBm router: about -20 dBm at 1 m with 0 dBi antennas
  channel: {beta_dbm: -20.0, eta: 3.0, shadowing: {sigma_db: 5.0, xc_m: 3.0}, fading: {nakagami_m: 2.0}}

plan:
  kind: survey
  speed_m_s: 0.3
  routes:
    - {name: corridor-1-1, points_m: [[3, 9.0], [10, 9.0]]}
    - {name: corridor-1-2, points_m: [[10, 9.0], [17, 9.0]]}
    - {name: corridor-1-3, points_m: [[17, 9.0], [24, 9.0]]}
    - {name: corridor-1-4, points_m: [[24, 9.0], [31, 9.0]]}
    - {name: corridor-1-5, points_m: [[31, 9.0], [38, 9.0]]}
    - {name: corridor-2-1, points_m: [[38, 10.0], [31, 10.0]]}
    - {name: corridor-2-2, points_m: [[31, 10.0], [24, 10.0]]}
    - {name: corridor-2-3, points_m: [[24, 10.0], [17, 10.0]]}
    - {name: corridor-2-4, points_m: [[17, 10.0], [10, 10.0]]}
    - {name: corridor-2-5, points_m: [[10, 10.0], [3, 10.0]]}
    - {name: corridor-3-1, points_m: [[3, 11.0], [10, 11.0]]}
    - {name: corridor-3-2, points_m: [[10, 11.0], [17, 11.0]]}
    - {name: corridor-3-3, points_m: [[17, 11.0], [24, 11.0]]}
    - {name: corridor-3-4, points_m: [[24, 11.0], [31, 11.0]]}
    - {name: corridor-3-5, points_m: [[31, 11.0], [38, 11.0]]}
    - {name: room-s1-lane1, points_m: [[1.0, 2.0], [9.0, 2.0]]}
    - {name: room-s1-lane2, points_m: [[9.0, 4.0], [1.0, 4.0]]}
    - {name: room-s1-lane3, points_m: [[1.0, 6.0], [9.0, 6.0]]}
    - {name: room-s1-north-south, points_m: [[3.0, 1.0], [3.0, 7.0]]}
    - {name: room-s1-south-north, points_m: [[7.0, 7.0], [7.0, 1.0]]}
    - {name: room-s1-ell, points_m: [[1.5, 1.0], [8.5, 1.0], [8.5, 7.0]]}
    - {name: room-s2-lane1, points_m: [[11.0, 2.0], [19.0, 2.0]]}
    - {name: room-s2-lane2, points_m: [[19.0, 4.0], [11.0, 4.0]]}
    - {name: room-s2-lane3, points_m: [[11.0, 6.0], [19.0, 6.0]]}
    - {name: room-s2-north-south, points_m: [[13.0, 1.0], [13.0, 7.0]]}
    - {name: room-s2-south-north, points_m: [[17.0, 7.0], [17.0, 1.0]]}
    - {name: room-s2-ell, points_m: [[11.5, 1.0], [18.5, 1.0], [18.5, 7.0]]}
    - {name: room-s3-lane1, points_m: [[21.0, 2.0], [29.0, 2.0]]}
    - {name: room-s3-lane2, points_m: [[29.0, 4.0], [21.0, 4.0]]}
    - {name: room-s3-lane3, points_m: [[21.0, 6.0], [29.0, 6.0]]}
    - {name: room-s3-north-south, points_m: [[23.0, 1.0], [23.0, 7.0]]}
    - {name: room-s3-south-north, points_m: [[27.0, 7.0], [27.0, 1.0]]}
    - {name: room-s3-ell, points_m: [[21.5, 1.0], [28.5, 1.0], [28.5, 7.0]]}
    - {name: room-s4-lane1, points_m: [[31.0, 2.0], [39.0, 2.0]]}
    - {name: room-s4-lane2, points_m: [[39.0, 4.0], [31.0, 4.0]]}
    - {name: room-s4-lane3, points_m: [[31.0, 6.0], [39.0, 6.0]]}
    - {name: room-s4-north-south, points_m: [[33.0, 1.0], [33.0, 7.0]]}
    - {name: room-s4-south-north, points_m: [[37.0, 7.0], [37.0, 1.0]]}
    - {name: room-s4-ell, points_m: [[31.5, 1.0], [38.5, 1.0], [38.5, 7.0]]}
    - {name: room-n1-lane1, points_m: [[1.0, 14.0], [9.0, 14.0]]}
    - {name: room-n1-lane2, points_m: [[9.0, 16.0], [1.0, 16.0]]}
    - {name: room-n1-lane3, points_m: [[1.0, 18.0], [9.0, 18.0]]}
    - {name: room-n1-north-south, points_m: [[3.0, 13.0], [3.0, 19.0]]}
    - {name: room-n1-south-north, points_m: [[7.0, 19.0], [7.0, 13.0]]}
    - {name: room-n1-ell, points_m: [[1.5, 19.0], [8.5, 19.0], [8.5, 13.0]]}
    - {name: room-n2-lane1, points_m: [[11.0, 14.0], [19.0, 14.0]]}
    - {name: room-n2-lane2, points_m: [[19.0, 16.0], [11.0, 16.0]]}
    - {name: room-n2-lane3, points_m: [[11.0, 18.0], [19.0, 18.0]]}
    - {name: room-n2-north-south, points_m: [[13.0, 13.0], [13.0, 19.0]]}
    - {name: room-n2-south-north, points_m: [[17.0, 19.0], [17.0, 13.0]]}
    - {name: room-n2-ell, points_m: [[11.5, 19.0], [18.5, 19.0], [18.5, 13.0]]}
    - {name: room-n3-lane1, points_m: [[21.0, 14.0], [29.0, 14.0]]}
    - {name: room-n3-lane2, points_m: [[29.0, 16.0], [21.0, 16.0]]}
    - {name: room-n3-lane3, points_m: [[21.0, 18.0], [29.0, 18.0]]}
    - {name: room-n3-north-south, points_m: [[23.0, 13.0], [23.0, 19.0]]}
    - {name: room-n3-south-north, points_m: [[27.0, 19.0], [27.0, 13.0]]}
    - {name: room-n3-ell, points_m: [[21.5, 19.0], [28.5, 19.0], [28.5, 13.0]]}
    - {name: room-n4-lane1, points_m: [[31.0, 14.0], [39.0, 14.0]]}
    - {name: room-n4-lane2, points_m: [[39.0, 16.0], [31.0, 16.0]]}
    - {name: room-n4-lane3, points_m: [[31.0, 18.0], [39.0, 18.0]]}
    - {name: room-n4-north-south, points_m: [[33.0, 13.0], [33.0, 19.0]]}
    - {name: room-n4-south-north, points_m: [[37.0, 19.0], [37.0, 13.0]]}
    - {name: room-n4-ell, points_m: [[31.5, 19.0], [38.5, 19.0], [38.5, 13.0]]}
    - {name: door-s-5, points_m: [[5.0, 10.0], [5.0, 6.0]]}
    - {name: door-s-15, points_m: [[15.0, 10.0], [15.0, 6.0]]}
    - {name: door-s-25, points_m: [[25.0, 10.0], [25.0, 6.0]]}
    - {name: door-s-35, points_m: [[35.0, 10.0], [35.0, 6.0]]}
    - {name: door-n-5, points_m: [[5.0, 10.0], [5.0, 14.0]]}
    - {name: door-n-15, points_m: [[15.0, 10.0], [15.0, 14.0]]}
    - {name: door-n-25, points_m: [[25.0, 10.0], [25.0, 14.0]]}
