"""Robot descriptions as data with their sources: the KUKA LBR iiwa 14 and its gripper.

Imports the core modules only; the controller compiles a description into a kinematics model, the world into
a simulated robot.
"""
