# Configuration of the shore side (dashboard + recorder, deploy/Containerfile). The station's
# router is reached over the tether / radio link; set its address here or with
# CORMORANT_BUS__CONNECT='["tcp/<station>:7447"]'.
dock: dock1
bus:
  mode: client
  connect: ["tcp/192.168.2.2:7447"]
  listen: []
record:
  directory: /var/lib/cormorant/trials
dashboard:
  host: 0.0.0.0
  port: 8000
