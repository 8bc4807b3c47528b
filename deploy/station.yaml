# Configuration of a station (Jetson): /etc/cormorant/station.yaml, named by CORMORANT_CONFIG in
# the systemd units. Every field and its unit: docs/configuration.md.
dock: dock1
bus:
  mode: peer
  # the station's router (cormorant-router.service); keys are cormorant/dock1/...
  connect: ["tcp/127.0.0.1:7447"]
  listen: []
drivers:
  stereo: hardware
  pressure: hardware
  clamp: hardware
  nav: hardware
  thrusters: hardware
  camera_left: "0"
  camera_right: "1"
  calibration: /etc/cormorant/stereo.yaml
  serial_port: /dev/ttyUSB0
record:
  directory: /var/lib/cormorant/trials
  image_rate_hz: 5.0
  jpeg_quality: 80
dashboard:
  host: 0.0.0.0
  port: 8000
