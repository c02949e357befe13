# Real Baxter, left hand camera (640x400), hand-eye calibration: endpoint <- camera.
# Start values from baxter_description (left_hand -> left_hand_camera, endpoint = left_gripper
# 0.1577 m beyond left_hand); refine them with a hand-eye calibration and check with
# `robot check-calibration` (measure the pixels of the check points with the arm at its vision pose).
camera:
  name: left_hand_camera
  topic: /cameras/left_hand_camera/image
  width: 640
  height: 400
  fx: 405.0
  fy: 405.0
  cx: 320.0
  cy: 200.0
  distortion: [0.0, 0.0, 0.0, 0.0, 0.0]
extrinsic:
  mode: hand_eye      # endpoint (left_gripper) <- camera optical frame
  transform:
    translation: [0.03825, 0.012, -0.142345]
    rpy: [0.0, 0.0, -1.5707963]
table_height: -0.22
gripper:
  min_opening: 0.016
  max_opening: 0.0576
  margin: 0.01
  finger_depth: 0.02
  table_clearance: 0.005
  finger_thickness: 0.01  # extended narrow fingers along the closing direction (baxter_description)
workspace:
  min: [0.45, -0.10, -0.215]
  max: [0.95, 0.60, 0.35]
pick:
  limb: left
  hover_height: 0.15
  lift_height: 0.15
  max_age_s: 0.5
  attempts: 3         # picks on fresh frames while nothing is held after the lift (chosen in the simulated cell)
  carry_speed_ratio: 0.1  # lift and carry at a third of the SDK's default 0.3 (chosen on validation scenes)
  refit: true         # every grasp refused: turn the too thin ones, fit the too wide ones (chosen on the simulated cell's validation objects)
  handover:           # where the object is offered after the lift
    translation: [0.70, 0.55, 0.15]
    quaternion: [0.0, 1.0, 0.0, 0.0]
check_points: []
