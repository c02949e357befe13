"""PyBullet grasp simulation: scenes, a Baxter-like parallel gripper, physics-verified labels, evaluation.

Headless (DIRECT mode, TinyRenderer).  Modules: ``camera`` (intrinsics, pose,
pixel <-> world), ``spec`` (scene specs, exact JSON), ``randomise`` (domain
randomisation), ``scene`` (world building, settling, rendering), ``gripper``
(the gripper, grasp planning from a rectangle and depth), ``trial`` (executing
a grasp), ``labels`` (candidate grasps, Cornell-format labels), ``generate``
(datasets), ``engines`` (local processes or Ray), ``planners`` (model over ONNX / HTTP, baselines), ``evaluate``
(success and clearance rates), ``cli``.  See docs/SIM.md.
"""
