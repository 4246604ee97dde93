"""screwgraph: online estimation of articulated objects with factor graphs."""

__version__ = "0.1.0"
