"""The simulated world: a MuJoCo KUKA iiwa with a gripper, procedural cabinets, bring-your-own objects, an RGB-D camera.

``scene`` describes and builds the model (with ``cabinet``, ``cabinet_mjcf``, ``objects``, ``object_placement``,
``scene_io``; ``handle_point`` finds the part, joint and handle frame at a point of an object file, and
``registry_objects`` knows other projects' object files); ``sim_robot`` and ``camera`` implement :mod:`screwgraph.robot_interface`'s ``RobotInterface`` and
``CameraInterface``; ``sim_world`` puts them together for a trial, with the ground truth of ``front_lookup``,
``front_truth`` and ``grasp_check``. Estimation, control and perception never import it (pyproject's contracts).
"""
