# EXAMPLE calibration file: replace every number with values measured on your robot.
# One file per robot (calibration/<robot>.yaml); each section is owned by the procedure that
# writes it, and writers keep the sections they do not own.
robot: example-robot
servo:
  # Antenna servo: pulse (µs) -> antenna angle (deg), 0 deg = boresight along robot +x
  # (forward), positive counter-clockwise seen from above. This table is a plausible example
  # for a stock HS-7955TG (about 0.080 deg/us, slightly non-linear, with the horn mounted a
  # little off centre); it is NOT a measurement. Measure yours as the README describes.
  example: true
  label: HS-7955TG (example)
  date: null
  direction: ccw_positive
  servo_failsafe_setting: unknown  # hold / programmed position / limp when pulses stop
  min_us: 750
  max_us: 2250
  points:
    - [750, -61.5]
    - [1000, -41.2]
    - [1250, -20.6]
    - [1500, -0.4]
    - [1750, 19.9]
    - [2000, 40.3]
    - [2250, 60.8]
  backlash_deg: 0.6
  raw:
    # per pulse: mean angle approached from below, from above (deg)
    - {pulse_us: 750, from_below_deg: null, from_above_deg: -61.5}
    - {pulse_us: 1000, from_below_deg: -41.5, from_above_deg: -40.9}
    - {pulse_us: 1250, from_below_deg: -20.9, from_above_deg: -20.3}
    - {pulse_us: 1500, from_below_deg: -0.7, from_above_deg: -0.1}
    - {pulse_us: 1750, from_below_deg: 19.6, from_above_deg: 20.2}
    - {pulse_us: 2000, from_below_deg: 40.0, from_above_deg: 40.6}
    - {pulse_us: 2250, from_below_deg: 60.8, from_above_deg: null}
