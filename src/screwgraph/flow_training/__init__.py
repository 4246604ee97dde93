"""Training the flow network, kept apart from running it: rendered training views, ground-truth flow, training.

May import the simulator (:mod:`screwgraph.world`) to render its data; runtime perception never imports this.
"""
