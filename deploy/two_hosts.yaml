# A workstation and a robot's own computer. The robot runs its agent (`chorus agent --manifest
# deploy/two_hosts.yaml --host robot`, at boot: deploy/systemd/chorus-agent@.service); on the workstation
# `chorus up deploy/two_hosts.yaml --host workstation` starts the workstation's services and asks the
# robot's agent for the robot's, and stopping it (or its vanishing) stops them all. (Or run `chorus up
# ... --host robot` on the robot by hand and `--local-only` on the workstation.) Name the machines like the
# hosts and --host can be left out. Each host runs its Zenoh router; the routers connect to each other
# (by default each connects to every other host's listen endpoints); each service is a peer of its own
# host's router. Edit the addresses to your network.
robot: robot1
hosts:
  workstation:
    description: teleoperation and policy inference (GPU if any)
    zenoh:
      listen: [tcp/192.168.1.10:7447]
  robot:
    description: the robot's computer, next to the hardware
    zenoh:
      listen: [tcp/192.168.1.20:7447]
services:
  - name: signal
    kind: signal_generator
    host: robot
    rates: {loop: 100}
  - name: state_monitor
    kind: stream_monitor
    host: workstation
    params: {topic: state, stale_after_s: 0.2}
