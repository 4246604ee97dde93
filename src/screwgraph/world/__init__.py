"""The simulated world: a MuJoCo KUKA iiwa with a gripper, procedural cabinets and an RGB-D camera.

This package implements :class:`screwgraph.robot_interface.RobotInterface` and
:class:`screwgraph.robot_interface.CameraInterface`; nothing outside ``screwgraph.world`` and the CLI imports it.
"""
