# Simulated cell (robot pick --sim): a fixed camera 0.30 m above the table, tilted ~9.5 degrees,
# Baxter's left limb with the electric gripper and extended narrow fingers (as in its URDF).
camera:
  name: sim_fixed_camera
  width: 640
  height: 480
  fx: 579.41          # 45 degree vertical field of view
  fy: 579.41
  cx: 320.0
  cy: 240.0
  distortion: []
extrinsic:
  mode: fixed         # base <- camera optical frame (x right, y down, z forward)
  transform:
    translation: [0.70, 0.32, 0.10]
    quaternion: [-0.704697, 0.704697, -0.058323, 0.058323]
table_height: -0.20   # table surface z in base (m)
gripper:
  min_opening: 0.016  # fingertip gap closed / fully open, extended narrow fingers
  max_opening: 0.0576
  margin: 0.02
  finger_depth: 0.03
  table_clearance: 0.006  # with min_opening, the fingers sim generate --fingers cell labels with (sim.cell.fingers)
  finger_thickness: 0.01  # extended narrow fingers along the closing direction (baxter_description)
workspace:
  min: [0.45, 0.0, -0.199]
  max: [1.00, 0.65, 0.30]
pick:
  limb: left
  hover_height: 0.15
  lift_height: 0.15
  max_age_s: 5.0      # the renderer and a CPU service are slow; a real cell uses ~0.5 s
  attempts: 3         # picks on fresh frames while nothing is held after the lift (chosen on the simulated cell's validation objects)
  carry_speed_ratio: 0.1  # lift and carry at a third of the SDK's default 0.3 (chosen on validation scenes)
  refit: true         # every grasp refused: turn the too thin ones, fit the too wide ones (chosen on the simulated cell's validation objects)
check_points:         # surveyed points; --sim renders a marker at each and finds it in the image
  - {name: centre, base: [0.75, 0.32, -0.20]}
  - {name: near-left, base: [0.68, 0.38, -0.20]}
  - {name: near-right, base: [0.68, 0.26, -0.20]}
  - {name: far-left, base: [0.82, 0.38, -0.20]}
  - {name: far-right, base: [0.82, 0.26, -0.17]}
