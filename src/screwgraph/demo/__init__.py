"""``screwgraph demo``: the whole system once, on the built-in scene: click, mask, flow, prior, grasp, open.

``demo_command`` is the command line (its parser and ``run_from_args``); ``demo_run`` runs the trial and writes
the files; ``demo_pictures`` draws the camera, mask and flow pictures; ``demo_summary`` writes ``summary.json``
and ``summary.md`` and the lines printed for people.
"""
