# Configuration of a station (Jetson): /etc/cormorant/station.yaml, named by CORMORANT_CONFIG in
# the systemd units. Every field and its unit: docs/configuration.md.
dock: dock1
bus:
  # Every station process is a peer that meets the others at the station's router
  # (cormorant-router.service) and then talks to them directly over loopback: each listens on
  # an ephemeral loopback port (port 0) that the router's gossip hands to the others. So the
  # drivers-to-service loop does not go through the router and survives it restarting; the
  # shore only ever reaches the router. (Peers with no listen endpoint could not mesh, and a
  # Zenoh router does not relay between peers: they would not hear each other.)
  #
  # The direct links are mutual TLS on loopback, so that each process knows who the other is
  # (its certificate's common name), and every process drops actuator commands that do not come
  # from the statechart service (command_publishers; Zenoh's access control at each process's
  # ingress). The router's ACL covers only what passes through the router, which is what comes
  # from off the station; these links never do. Each unit names its own certificate
  # (CORMORANT_BUS__TLS_CERTIFICATE / _TLS_PRIVATE_KEY in deploy/systemd/); the link to the
  # router stays plain TCP on loopback. docs/deployment.md: "Who may command the station".
  mode: peer
  connect: ["tcp/127.0.0.1:7447"]
  listen: ["tls/127.0.0.1:0"]
  tls_root_ca: /etc/cormorant/tls/station-ca.pem
  command_publishers: ["cormorant-service"]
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
