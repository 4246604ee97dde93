"""The custom GTSAM factors of the graph: articulation, kinematic (pose measurements), affordance prior, gauge.

Each module states its residual and has its Jacobians checked against numerical derivatives in the tests.
"""
