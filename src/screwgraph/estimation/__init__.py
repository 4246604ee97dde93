"""The estimator: the paper's factor graph, its initial guess, batch and online (marginalised) solves, the joint type.

Imports the core modules only (``screw``, ``trajectory``, ``noise_profile``, ``errors``); never control,
perception, robots, world, or anything above them.
"""
