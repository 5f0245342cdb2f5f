# deploy/two_hosts.yaml with TLS between the hosts and access control on the robot's router.
#
# Certificates: a CA and one certificate per host, e.g. with openssl:
#   openssl req -x509 -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -days 3650 \
#       -keyout ca.key -out ca.pem -subj /CN=chorus-ca
#   openssl req -newkey ec -pkeyopt ec_paramgen_curve:P-256 -nodes -keyout robot.key -out robot.csr -subj /CN=robot
#   openssl x509 -req -in robot.csr -CA ca.pem -CAkey ca.key -CAcreateserial -days 3650 -out robot.pem \
#       -extfile <(printf "subjectAltName=IP:192.168.1.20")
# (the same for the workstation), copied to /etc/chorus/tls/ on each machine.
#
# Services reach their own router over loopback TCP; only the router-to-router link crosses the network,
# and it is TLS with mutual authentication. The robot's router refuses joint and base commands
# (cmd/**) arriving from the workstation's certificate: only services on the robot itself drive the
# actuators; the workstation sends teleop and policy commands, which the robot's controller vets.
robot: robot1
hosts:
  workstation:
    zenoh:
      listen: [tcp/127.0.0.1:7447, tls/192.168.1.10:7448]
      connect: [tls/192.168.1.20:7448]
      overrides:
        transport/link/tls/root_ca_certificate: /etc/chorus/tls/ca.pem
        transport/link/tls/listen_certificate: /etc/chorus/tls/workstation.pem
        transport/link/tls/listen_private_key: /etc/chorus/tls/workstation.key
        transport/link/tls/connect_certificate: /etc/chorus/tls/workstation.pem
        transport/link/tls/connect_private_key: /etc/chorus/tls/workstation.key
        transport/link/tls/enable_mtls: true
  robot:
    zenoh:
      listen: [tcp/127.0.0.1:7447, tls/192.168.1.20:7448]
      connect: []
      overrides:
        transport/link/tls/root_ca_certificate: /etc/chorus/tls/ca.pem
        transport/link/tls/listen_certificate: /etc/chorus/tls/robot.pem
        transport/link/tls/listen_private_key: /etc/chorus/tls/robot.key
        transport/link/tls/connect_certificate: /etc/chorus/tls/robot.pem
        transport/link/tls/connect_private_key: /etc/chorus/tls/robot.key
        transport/link/tls/enable_mtls: true
        access_control:
          enabled: true
          default_permission: allow
          rules:
            - id: no_remote_actuation
              permission: deny
              flows: [ingress]
              messages: [put, delete]
              key_exprs: ["chorus/*/cmd/**"]
          subjects:
            - id: workstation
              cert_common_names: [workstation]
          policies:
            - rules: [no_remote_actuation]
              subjects: [workstation]
services:
  - name: signal
    kind: signal_generator
    host: robot
  - name: state_monitor
    kind: stream_monitor
    host: workstation
