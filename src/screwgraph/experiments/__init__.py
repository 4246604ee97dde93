"""The paper's experiments: hand guiding (Sec. V-B) with its baselines, the full system (Sec. V-C), vision.

May import anything below the CLI (trials, world, perception, control, estimation, flow training).
"""
