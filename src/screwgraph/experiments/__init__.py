"""The paper's experiments: hand guiding (Sec. V-B) with its baselines, the full system (Sec. V-C), vision;
and randomized campaigns of hundreds of trials (``campaign``, ``campaign_trials``, ``campaign_report``).

May import anything below the CLI (trials, world, perception, control, estimation, flow training).
"""
