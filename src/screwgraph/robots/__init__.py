"""Robot descriptions as data with their sources: the KUKA LBR iiwa 14 and its gripper, and the mobile base.

Imports the core modules only; the controller compiles a description into a kinematics model, the world into
a simulated robot.
"""
