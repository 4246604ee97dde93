"""Training the flow network, kept apart from running it: the samples, their rendered views and masks, dataset
files, ground-truth flow, the loss and the training, one module each.

May import the simulator (:mod:`screwgraph.world`) to render its data; runtime perception never imports this.
"""
