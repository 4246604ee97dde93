"""The simulated world: a MuJoCo KUKA iiwa with a gripper, procedural cabinets, bring-your-own objects, an RGB-D camera.

``scene`` describes and builds the model (with ``cabinet``, ``cabinet_mjcf``, ``objects``, ``object_placement``,
``scene_io``); ``sim_robot`` and ``camera`` implement :mod:`screwgraph.robot_interface`'s ``RobotInterface`` and
``CameraInterface``; ``sim_world`` puts them together for a trial, with the ground truth of ``front_lookup``,
``front_truth`` and ``grasp_check``. Estimation, control and perception never import it (pyproject's contracts).
"""
