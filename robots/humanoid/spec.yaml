# The default robot: a humanoid in the Fourier GR-1 layout of the paper, built from primitive shapes.
# Joint order here is the order of every joint vector on the bus; its hash travels with them.
name: chorus_humanoid
description: GR-1-like humanoid, 44 actuated joints (legs 2x6, waist 3, head 3, arms 2x7, hands 2x6)
variants:
  shelf: shelf.xml
  free: free.xml
upper_body_groups: [head, left_arm, right_arm, left_hand, right_hand]
leg_groups: [left_leg, right_leg]
end_effectors:
  - {name: left_hand, site: left_hand_ee}
  - {name: right_hand, site: right_hand_ee}
head_frame: head_camera_site
base_frame: pelvis_site
cameras:
  - {name: head_rgb, kind: rgb, camera: head_camera, width: 128, height: 128, fovy_deg: 70.0, rate_hz: 20.0}
  - {name: head_depth, kind: depth, camera: head_camera, width: 128, height: 128, fovy_deg: 70.0, rate_hz: 20.0}
  - {name: left_wrist_rgb, kind: rgb, camera: left_wrist_camera, width: 128, height: 128, fovy_deg: 80.0, rate_hz: 20.0}
  - {name: right_wrist_rgb, kind: rgb, camera: right_wrist_camera, width: 128, height: 128, fovy_deg: 80.0, rate_hz: 20.0}
# Gains: the leg gains are what lets PD alone hold the free-standing robot at the default pose
# (tests/test_robot_models.py). With 200 / 6 on every leg joint it sank and fell over backwards within
# 2-5 s: two 200 N·m/rad ankles are softer than the body pivoting on them (m·g·h ≈ 520 N·m/rad), and
# in a sweep it needed knee >= ~500 and ankle pitch >= ~600. Knee 600 / ankle 800 / hip 400 with kd 20
# leave a margin and take a 0.3 m/s push. Waist 500 / 10 keeps its gravity sag near 0.02 rad.
# kd is the actuators' kv in the MJCF.
joints:
  - {name: left_hip_roll, group: left_leg, lower: -0.09, upper: 0.79, velocity_limit: 12.0, effort_limit: 150.0, default: 0.0, kp: 300.0, kd: 20.0}
  - {name: left_hip_yaw, group: left_leg, lower: -0.7, upper: 0.7, velocity_limit: 12.0, effort_limit: 150.0, default: 0.0, kp: 200.0, kd: 20.0}
  - {name: left_hip_pitch, group: left_leg, lower: -1.75, upper: 0.7, velocity_limit: 12.0, effort_limit: 150.0, default: -0.25, kp: 400.0, kd: 20.0}
  - {name: left_knee_pitch, group: left_leg, lower: -0.09, upper: 1.92, velocity_limit: 12.0, effort_limit: 150.0, default: 0.5, kp: 600.0, kd: 20.0}
  - {name: left_ankle_pitch, group: left_leg, lower: -1.05, upper: 0.52, velocity_limit: 12.0, effort_limit: 150.0, default: -0.25, kp: 800.0, kd: 20.0}
  - {name: left_ankle_roll, group: left_leg, lower: -0.44, upper: 0.44, velocity_limit: 12.0, effort_limit: 150.0, default: 0.0, kp: 300.0, kd: 20.0}
  - {name: right_hip_roll, group: right_leg, lower: -0.79, upper: 0.09, velocity_limit: 12.0, effort_limit: 150.0, default: 0.0, kp: 300.0, kd: 20.0}
  - {name: right_hip_yaw, group: right_leg, lower: -0.7, upper: 0.7, velocity_limit: 12.0, effort_limit: 150.0, default: 0.0, kp: 200.0, kd: 20.0}
  - {name: right_hip_pitch, group: right_leg, lower: -1.75, upper: 0.7, velocity_limit: 12.0, effort_limit: 150.0, default: -0.25, kp: 400.0, kd: 20.0}
  - {name: right_knee_pitch, group: right_leg, lower: -0.09, upper: 1.92, velocity_limit: 12.0, effort_limit: 150.0, default: 0.5, kp: 600.0, kd: 20.0}
  - {name: right_ankle_pitch, group: right_leg, lower: -1.05, upper: 0.52, velocity_limit: 12.0, effort_limit: 150.0, default: -0.25, kp: 800.0, kd: 20.0}
  - {name: right_ankle_roll, group: right_leg, lower: -0.44, upper: 0.44, velocity_limit: 12.0, effort_limit: 150.0, default: 0.0, kp: 300.0, kd: 20.0}
  - {name: waist_yaw, group: waist, lower: -1.05, upper: 1.05, velocity_limit: 4.0, effort_limit: 100.0, default: 0.0, kp: 500.0, kd: 10.0}
  - {name: waist_pitch, group: waist, lower: -0.52, upper: 1.22, velocity_limit: 4.0, effort_limit: 100.0, default: 0.0, kp: 500.0, kd: 10.0}
  - {name: waist_roll, group: waist, lower: -0.7, upper: 0.7, velocity_limit: 4.0, effort_limit: 100.0, default: 0.0, kp: 500.0, kd: 10.0}
  - {name: head_yaw, group: head, lower: -1.2, upper: 1.2, velocity_limit: 3.0, effort_limit: 10.0, default: 0.0, kp: 20.0, kd: 1.0}
  - {name: head_pitch, group: head, lower: -0.5, upper: 0.9, velocity_limit: 3.0, effort_limit: 10.0, default: 0.7, kp: 20.0, kd: 1.0}
  - {name: head_roll, group: head, lower: -0.35, upper: 0.35, velocity_limit: 3.0, effort_limit: 10.0, default: 0.0, kp: 20.0, kd: 1.0}
  - {name: left_shoulder_pitch, group: left_arm, lower: -2.79, upper: 1.92, velocity_limit: 4.0, effort_limit: 60.0, default: -0.3, kp: 120.0, kd: 4.0}
  - {name: left_shoulder_roll, group: left_arm, lower: -0.57, upper: 3.27, velocity_limit: 4.0, effort_limit: 60.0, default: 0.2, kp: 120.0, kd: 4.0}
  - {name: left_shoulder_yaw, group: left_arm, lower: -2.97, upper: 2.97, velocity_limit: 4.0, effort_limit: 60.0, default: 0.0, kp: 120.0, kd: 4.0}
  - {name: left_elbow_pitch, group: left_arm, lower: -2.27, upper: 0.1, velocity_limit: 4.0, effort_limit: 60.0, default: -0.9, kp: 120.0, kd: 4.0}
  - {name: left_wrist_yaw, group: left_arm, lower: -2.97, upper: 2.97, velocity_limit: 4.0, effort_limit: 60.0, default: 0.0, kp: 120.0, kd: 4.0}
  - {name: left_wrist_roll, group: left_arm, lower: -0.96, upper: 0.87, velocity_limit: 4.0, effort_limit: 60.0, default: 0.0, kp: 120.0, kd: 4.0}
  - {name: left_wrist_pitch, group: left_arm, lower: -0.61, upper: 0.61, velocity_limit: 4.0, effort_limit: 60.0, default: 0.0, kp: 120.0, kd: 4.0}
  - {name: right_shoulder_pitch, group: right_arm, lower: -2.79, upper: 1.92, velocity_limit: 4.0, effort_limit: 60.0, default: -0.3, kp: 120.0, kd: 4.0}
  - {name: right_shoulder_roll, group: right_arm, lower: -3.27, upper: 0.57, velocity_limit: 4.0, effort_limit: 60.0, default: -0.2, kp: 120.0, kd: 4.0}
  - {name: right_shoulder_yaw, group: right_arm, lower: -2.97, upper: 2.97, velocity_limit: 4.0, effort_limit: 60.0, default: 0.0, kp: 120.0, kd: 4.0}
  - {name: right_elbow_pitch, group: right_arm, lower: -2.27, upper: 0.1, velocity_limit: 4.0, effort_limit: 60.0, default: -0.9, kp: 120.0, kd: 4.0}
  - {name: right_wrist_yaw, group: right_arm, lower: -2.97, upper: 2.97, velocity_limit: 4.0, effort_limit: 60.0, default: 0.0, kp: 120.0, kd: 4.0}
  - {name: right_wrist_roll, group: right_arm, lower: -0.87, upper: 0.96, velocity_limit: 4.0, effort_limit: 60.0, default: 0.0, kp: 120.0, kd: 4.0}
  - {name: right_wrist_pitch, group: right_arm, lower: -0.61, upper: 0.61, velocity_limit: 4.0, effort_limit: 60.0, default: 0.0, kp: 120.0, kd: 4.0}
  - {name: left_index, group: left_hand, lower: 0.0, upper: 1.65, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: left_middle, group: left_hand, lower: 0.0, upper: 1.65, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: left_ring, group: left_hand, lower: 0.0, upper: 1.65, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: left_pinky, group: left_hand, lower: 0.0, upper: 1.65, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: left_thumb_yaw, group: left_hand, lower: -2.09, upper: 0.0, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: left_thumb_pitch, group: left_hand, lower: 0.0, upper: 1.0, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: right_index, group: right_hand, lower: 0.0, upper: 1.65, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: right_middle, group: right_hand, lower: 0.0, upper: 1.65, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: right_ring, group: right_hand, lower: 0.0, upper: 1.65, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: right_pinky, group: right_hand, lower: 0.0, upper: 1.65, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: right_thumb_yaw, group: right_hand, lower: -2.09, upper: 0.0, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
  - {name: right_thumb_pitch, group: right_hand, lower: 0.0, upper: 1.0, velocity_limit: 6.0, effort_limit: 2.0, default: 0.0, kp: 3.0, kd: 0.1}
