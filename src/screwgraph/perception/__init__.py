"""Geometric perception for the vision prior: from a clicked pixel of an RGB-D frame to a twist prior.

The pipeline of the paper's "Initialization" section (all of it in one call:
:func:`~screwgraph.perception.vision_prior.vision_prior`):

1. :mod:`~screwgraph.perception.click_segmentation`: the user clicks the grasp point; the moving part under
   the click is masked (``geometric`` region growing on depth, ``oracle`` from the simulator's
   segmentation, or ``sam`` with a local Segment Anything checkpoint).
2. :mod:`~screwgraph.perception.point_cloud`: the masked depth pixels become points in the camera frame.
3. :mod:`~screwgraph.perception.flow_network` predicts each point's articulation flow in the camera frame
   (:mod:`~screwgraph.perception.articulation_flow` defines it; the true flow, for training and tests, is
   computed in the simulator by :mod:`~screwgraph.flow_training.ground_truth_flow`).
4. :mod:`~screwgraph.perception.affordance_prior`: a twist prior ``xi_tilde`` with a covariance is fitted
   to the points and their flow and handed to the estimator as a
   :class:`~screwgraph.estimation.factors.affordance_factor.TwistPrior`. The fit's input is
   :mod:`~screwgraph.perception.flow_fit_problem`; its methods are the paper's two-plane method
   (:mod:`~screwgraph.perception.two_plane_fit`) and a robust linear screw fit
   (:mod:`~screwgraph.perception.linear_screw_fit`, on the rigid velocity field of
   :mod:`~screwgraph.perception.rigid_flow_field`); :mod:`~screwgraph.perception.twist_covariance` gives
   the covariance.

The grasp at the click comes from the same view: :mod:`~screwgraph.perception.handle_grasp` finds the handle
standing off the clicked part and gives its frame (face normal, handle axis, centre line) in the handle-site
convention the controller consumes.

Every perception failure (a click off the image or on the floor, no depth, an empty mask, too few points)
raises :class:`PerceptionError`, so that a caller can report it in one line and run without a prior.
Nothing here imports the simulator or the training code (pyproject's import contracts), so the same code
runs on a real camera's frames.
"""

from __future__ import annotations

from screwgraph.errors import ScrewgraphError


class PerceptionError(ScrewgraphError):
    """The camera data cannot give a mask or a prior (bad click, no depth, empty mask, degenerate flow).

    The message is one line that says what was wrong; the caller can go on without a vision prior.
    """


__all__ = ["PerceptionError"]
