"""One closed-loop trial: its config, scene, the camera step and network prior, the mobile base's step, the run,
scoring, pictures.

Joins the world to control, perception and estimation; the experiments, benchmarks, demo and CLI build on it.
"""
