# deploy/two_hosts.yaml with TLS between the hosts and access control on the robot's router.
#
# Certificates: a CA and one certificate per host, its common name the host's name:
#   chorus certs tls --host robot=192.168.1.20 --host workstation=192.168.1.10
# then ca.pem and a host's own .pem and .key copied to /etc/chorus/tls/ on that machine (ca.key stays off both).
#
# Services reach their own router over loopback TCP; only the router-to-router link crosses the network,
# and it is TLS with mutual authentication. The robot's router denies by default: its own services
# (loopback TCP) may do anything; the workstation's certificate may send teleop and policy commands (which
# the robot's controller vets), read every stream, use the services' introspection and source switch, ask
# which episode is running, and ask the robot's agent to start and stop the robot's services (`chorus up`
# on the workstation), never joint or base commands (cmd/**) or a reset; any other certificate, even of
# the same CA, nothing.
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
          # Whatever no rule allows is denied: another certificate of the same CA gets nothing through,
          # not even a subscription.
          default_permission: deny
          rules:
            # The robot's own services reach their router over loopback TCP: everything.
            - id: on_the_robot
              permission: allow
              flows: [ingress, egress]
              messages: [put, delete, declare_subscriber, query, declare_queryable, reply, liveliness_token,
                         declare_liveliness_subscriber, liveliness_query]
              key_exprs: ["**"]
            # The workstation may send teleop and policy commands (the robot's controller vets them),
            # never joint or base commands (cmd/**), and no reset of the simulator.
            - id: workstation_commands
              permission: allow
              flows: [ingress]
              messages: [put]
              key_exprs: ["chorus/*/teleop/command", "chorus/*/policy/*/*/command"]
            # Its router learns that the robot subscribes to them: a router forwards a put only toward
            # the subscribers it knows of, so without this no command would leave the workstation.
            - id: workstation_learns_command_subscribers
              permission: allow
              flows: [egress]
              messages: [declare_subscriber]
              key_exprs: ["chorus/*/teleop/command", "chorus/*/policy/*/*/command"]
            # It may subscribe to every stream and receive it.
            - id: workstation_subscribes
              permission: allow
              flows: [ingress]
              messages: [declare_subscriber]
              key_exprs: ["chorus/**"]
            - id: workstation_receives
              permission: allow
              flows: [egress]
              messages: [put]
              key_exprs: ["chorus/**"]
            # Introspection and the source switch (chorus list / info / swap) of every host's services,
            # and its own services' tokens and queryables.
            - id: workstation_services
              permission: allow
              flows: [ingress, egress]
              messages: [query, reply, declare_queryable, liveliness_token, declare_liveliness_subscriber,
                         liveliness_query]
              key_exprs: ["chorus/services/**"]
            # The bus's description (message schemas, robot spec): it may ask and hear the answers,
            # never answer such queries itself.
            - id: workstation_asks_descriptions
              permission: allow
              flows: [ingress]
              messages: [query]
              key_exprs: ["chorus/schemas/**", "chorus/*/spec"]
            - id: workstation_hears_descriptions
              permission: allow
              flows: [egress]
              messages: [reply, declare_queryable]
              key_exprs: ["chorus/schemas/**", "chorus/*/spec"]
            # The running episode (sim/episode), so that an operator or recorder restarted on the
            # workstation joins it instead of waiting for the next start; asking never starts or ends one.
            - id: workstation_asks_the_episode
              permission: allow
              flows: [ingress]
              messages: [query]
              key_exprs: ["chorus/*/sim/episode"]
            - id: workstation_hears_the_episode
              permission: allow
              flows: [egress]
              messages: [reply, declare_queryable]
              key_exprs: ["chorus/*/sim/episode"]
            # The workstation's `chorus up` asks the robot's agent to start, stop and report the robot's
            # services (and `chorus logs`, `chorus policy deploy`), and owns what it started with a
            # liveliness token: when that goes, the agent stops them. No other certificate reaches the
            # agent: its requests are denied here, before the agent sees them.
            - id: workstation_asks_the_agent
              permission: allow
              flows: [ingress]
              messages: [query, liveliness_query, declare_liveliness_subscriber]
              key_exprs: ["chorus/agents/robot/**"]
            - id: workstation_owns_robot_services
              permission: allow
              flows: [ingress]
              messages: [liveliness_token]
              key_exprs: ["chorus/agents/robot/owners/*"]
            - id: workstation_hears_the_agent
              permission: allow
              flows: [egress]
              messages: [reply, declare_queryable, liveliness_token, declare_liveliness_subscriber]
              key_exprs: ["chorus/agents/robot/**"]
          subjects:
            - id: on_the_robot
              interfaces: [lo]
              link_protocols: [tcp]
            - id: workstation
              cert_common_names: [workstation]
              link_protocols: [tls]
          policies:
            - rules: [on_the_robot]
              subjects: [on_the_robot]
            - rules: [workstation_commands, workstation_learns_command_subscribers, workstation_subscribes,
                      workstation_receives, workstation_services, workstation_asks_descriptions,
                      workstation_hears_descriptions, workstation_asks_the_episode, workstation_hears_the_episode,
                      workstation_asks_the_agent, workstation_owns_robot_services,
                      workstation_hears_the_agent]
              subjects: [workstation]
services:
  - name: signal
    kind: signal_generator
    host: robot
  - name: state_monitor
    kind: stream_monitor
    host: workstation
