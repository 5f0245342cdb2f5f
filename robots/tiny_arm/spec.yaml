# A second robot: a 3-joint table-top arm with a two-finger gripper. It exists to show that adding a
# robot is an MJCF (arm.xml) plus this file, with no code; tests/test_robot_models.py loads both.
name: tiny_arm
description: 3-joint arm (base yaw, shoulder pitch, elbow pitch) with a 2-finger gripper, 5 joints
variants:
  fixed: arm.xml
upper_body_groups: [arm, gripper]
leg_groups: []
end_effectors:
  - {name: gripper, site: gripper_ee}
base_frame: base_site
cameras:
  - {name: wrist_rgb, kind: rgb, camera: wrist_camera, width: 64, height: 64, fovy_deg: 60.0, rate_hz: 20.0}
joints:
  - {name: base_yaw, group: arm, lower: -2.9, upper: 2.9, velocity_limit: 3.0, effort_limit: 20.0, default: 0.0, kp: 50.0, kd: 2.0}
  - {name: shoulder_pitch, group: arm, lower: -1.6, upper: 1.6, velocity_limit: 3.0, effort_limit: 20.0, default: 0.5, kp: 150.0, kd: 4.0}
  - {name: elbow_pitch, group: arm, lower: -0.1, upper: 2.6, velocity_limit: 3.0, effort_limit: 10.0, default: 1.2, kp: 100.0, kd: 3.0}
  - {name: left_finger, group: gripper, lower: 0.0, upper: 0.6, velocity_limit: 4.0, effort_limit: 1.0, default: 0.0, kp: 2.0, kd: 0.05}
  - {name: right_finger, group: gripper, lower: 0.0, upper: 0.6, velocity_limit: 4.0, effort_limit: 1.0, default: 0.0, kp: 2.0, kd: 0.05}
