# Random pair measurements around a walled room with a column inside. TX and RX stand at random
# positions on the accessible perimeter (a corridor 1.5 m outside the room's walls), never on the
# same side; part of the north and east corridors is blocked (furniture). Antennas point along
# the line between the robots.
campaign: random-occluded
description: random TX/RX pairs through a walled room with an occluded column
frequency_mhz: 2437

floor_plan:
  name: walled-room
  bounds_m: [0.0, 0.0, 14.0, 14.0]
  walls:
    - {points: [[3.0, 3.0], [11.0, 3.0], [11.0, 11.0], [3.0, 11.0], [3.0, 3.0]],
       thickness_m: 0.2, attenuation_db_per_m: 15.0, material: drywall}
  obstacles:
    - {name: column, polygon: [[6.5, 6.5], [7.5, 6.5], [7.5, 7.5], [6.5, 7.5]],
       attenuation_db_per_m: 40.0}

robots:
  tx1:
    role: tx
    base: {url: "socket://192.168.1.21:8101"}
    servo: {url: "/dev/ttyACM0?baud=57600", mount_yaw_deg: 90}   # horn mounted sideways
    antenna: {type: grid, gain_dbi: 15.0, beamwidth_deg: 21.0, height_m: 0.5}
    start_pose: {x_m: 1.5, y_m: 1.5, heading_deg: 0.0}
  rx1:
    role: rx
    base: {url: "socket://192.168.1.22:8101"}
    servo: {url: "/dev/ttyACM0?baud=57600", mount_yaw_deg: 90}   # horn mounted sideways
    rssi: {source: serial, url: "/dev/ttyUSB1?baud=115200"}
    antenna: {type: grid, gain_dbi: 15.0, beamwidth_deg: 21.0, height_m: 0.5}
    start_pose: {x_m: 12.5, y_m: 12.5, heading_deg: 180.0}

measurement: {mode: stop, packets_per_stop: 10, dwell_s: 0.5, sample_rate_hz: 20}

sim:
  seed: 3
  channel: {beta_dbm: -40.0, eta: 2.2, shadowing: {sigma_db: 1.0, xc_m: 2.0}, fading: {nakagami_m: 8.0}}

plan:
  kind: random
  perimeter_m: [1.5, 1.5, 12.5, 12.5]
  pairs: 30
  seed: 11
  margin_m: 0.3
  forbidden_m:
    - [[1.5, 12.5], [6.0, 12.5]]      # north corridor, west half: shelves
    - [[12.5, 1.5], [12.5, 4.0]]      # east corridor, south end: a door that must stay clear
  speed_m_s: 0.5
