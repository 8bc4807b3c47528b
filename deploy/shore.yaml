# Configuration of the shore side (dashboard + recorder, deploy/Containerfile). The station's
# router is reached over the tether / radio link with mutual TLS; set its address here or with
# CORMORANT_BUS__CONNECT='["tls/<station>:7448"]'. The certificate (CN cormorant-shore) is signed
# by the station's CA; mount the three files at /etc/cormorant/tls. Its actuator commands would
# be dropped by the router: the shore commands through the service (REST), never the bus.
dock: dock1
bus:
  mode: client
  connect: ["tls/192.168.2.2:7448"]
  listen: []
  tls_root_ca: /etc/cormorant/tls/station-ca.pem
  tls_certificate: /etc/cormorant/tls/cormorant-shore.pem
  tls_private_key: /etc/cormorant/tls/cormorant-shore.key
record:
  directory: /var/lib/cormorant/trials
dashboard:
  host: 0.0.0.0
  port: 8000
