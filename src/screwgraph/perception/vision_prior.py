"""The vision prior of the paper's "Initialization" section: one click on an RGB-D frame to a twist prior.

Usage::

    from screwgraph.perception.vision_prior import vision_prior
    result = vision_prior(frame, (u, v))           # frame: an RGBDFrame, (u, v): the clicked pixel
    if result.failure is None:
        prior = result.prior                       # a TwistPrior in the world frame, for the estimator
    else:
        print(result.failure)                      # one line: what was wrong; go on without a prior

The stages, each timed (:attr:`VisionPrior.timings_s`, seconds of wall time):

1. ``segment``: the mask of the part under the click
   (:func:`~screwgraph.perception.click_segmentation.segment_click`, ``geometric`` by default);
2. ``network_load``: loading the committed weights, the first time only (0 afterwards);
3. ``cloud``: its pixels with depth back-projected into the OpenCV camera frame
   (:func:`~screwgraph.perception.point_cloud.masked_cloud`), then ``n_subsets`` disjoint random
   subsets (seeded) of ``subset_points`` each drawn from them: by default 4 of
   :data:`~screwgraph.perception.flow_network.NETWORK_POINTS` = 512, the number every training sample
   of the network had (``FlowDatasetConfig.n_points``), so each pass sees a cloud like those it was
   trained on, and at most ``n_subsets * subset_points`` points go to the network (a mask has many
   thousands). A part with fewer points gets fewer subsets (at least one, of all its points). A network
   trained with context (``network.context_points`` > 0, as the committed one is) gets that many of
   each subset's points from the ring of pixels around the mask
   (:func:`~screwgraph.perception.point_cloud.context_ring`, as wide as in training), drawn at random,
   and the rest from the mask; only the mask points' flow is kept (``points_cam``, ``flow_cam``). With
   no ring pixels (a mask that fills its surroundings) every point comes from the mask;
4. ``network``: the articulation flow of each subset, camera frame, in one batch
   (:meth:`~screwgraph.perception.flow_network.FlowNetwork.predict_flow_batch`), on one torch thread
   (:data:`NETWORK_THREADS`): the network's operations on 512 points are too small to gain from more, and
   a second thread waits whenever another process keeps the other core busy. Why several subsets: the fit
   to one subset's flow now and then gets the joint type wrong, and the fit to four subsets' flow did not
   in the runs measured, with smaller axis errors, for a few tens of milliseconds more (the numbers are in
   docs/design-measurements.md);
5. ``fit``: the twist prior with its covariance
   (:func:`~screwgraph.perception.affordance_prior.prior_from_flow`, its default method unless one is
   given), moved into the world frame with ``T_world_cam``.

The whole call runs with numpy's and scipy's OpenBLAS on :data:`BLAS_THREADS` (one) thread, restored
afterwards (:func:`~screwgraph.perception.blas_threads.limited_blas_threads`): its matrix products are
small, and with two BLAS threads each one waits for the other core whenever another job keeps it busy.

A click that cannot give a prior (outside the image, on the background or the floor, on a
pixel without depth, a mask that is empty, flow without motion) does not raise: the result has
``prior = None`` and a one-line ``failure`` (the :class:`~screwgraph.perception.PerceptionError`
message), so that the caller runs without a prior. Bad arguments (an unknown backend or method; a frame of the
wrong shape, which :class:`~screwgraph.robot_interface.RGBDFrame` refuses) still raise ``InputError``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation.factors.affordance_factor import TwistPrior
from screwgraph.perception import PerceptionError
from screwgraph.perception.affordance_prior import AffordanceFit, AffordanceFitConfig, prior_from_flow
from screwgraph.perception.articulation_flow import CONTEXT_RING_M
from screwgraph.perception.blas_threads import limited_blas_threads
from screwgraph.perception.click_segmentation import GeometricSegmentationConfig, segment_click
from screwgraph.perception.point_cloud import context_ring, masked_cloud, transform_points
from screwgraph.robot_interface import RGBDFrame
from screwgraph.screw import JointType

#: The stages, in the order they run (keys of :attr:`VisionPrior.timings_s`, with ``total``).
STAGES = ("segment", "network_load", "cloud", "network", "fit")
#: Torch threads for the network's forward pass (restored afterwards).
NETWORK_THREADS = 1
#: OpenBLAS threads (numpy's and scipy's) during the call, restored afterwards (see blas_threads).
BLAS_THREADS = 1


@dataclass(frozen=True)
class VisionPrior:
    """What the vision pipeline made of one click; fields after a failed stage are None.

    Attributes:
        click_px: the clicked pixel ``(u, v)`` (column, row) as given.
        backend: the segmentation backend used.
        mask: (h, w) bool, the clicked part's mask.
        n_mask_pixels: masked pixels with depth (0 without a mask).
        grasp_point_cam: (3,) the clicked pixel's point, OpenCV camera frame (m).
        points_cam: (N, 3) the mask points given to the network (its subsets, concatenated), camera frame (m).
        context_points_cam: (M, 3) the context points given with them (M = 0 without context).
        flow_cam: (N, 3) their predicted flow, camera frame (the longest vector about 1).
        fit: the affordance fit (type, twists and covariances in camera and world frames).
        prior: ``fit.to_twist_prior("network")``, world frame; None when the pipeline failed.
        T_world_cam: (4, 4) the camera pose used (OpenCV convention).
        timings_s: wall-clock seconds per stage (:data:`STAGES`) that ran, and ``total``.
        failure: None, or one line saying what was wrong (the prior is then None).
    """

    click_px: tuple[float, float]
    backend: str
    T_world_cam: np.ndarray
    mask: np.ndarray | None = None
    n_mask_pixels: int = 0
    grasp_point_cam: np.ndarray | None = None
    points_cam: np.ndarray | None = None
    context_points_cam: np.ndarray | None = None
    flow_cam: np.ndarray | None = None
    fit: AffordanceFit | None = None
    prior: TwistPrior | None = None
    timings_s: dict[str, float] = field(default_factory=dict)
    failure: str | None = None

    @property
    def joint_type(self) -> JointType | None:
        return None if self.fit is None else self.fit.joint_type

    @property
    def points_world(self) -> np.ndarray | None:
        return None if self.points_cam is None else transform_points(self.T_world_cam, self.points_cam)

    @property
    def flow_world(self) -> np.ndarray | None:
        """The flow rotated into the world frame (directions only; flow is a velocity field)."""
        return None if self.flow_cam is None else self.flow_cam @ self.T_world_cam[:3, :3].T

    @property
    def grasp_point_world(self) -> np.ndarray | None:
        return None if self.grasp_point_cam is None else transform_points(self.T_world_cam, self.grasp_point_cam)[0]


_network_cache: dict[str, object] = {}


def _committed_network():
    """The committed flow network, loaded once per process."""
    if "network" not in _network_cache:
        from screwgraph.perception.flow_network import load_flow_network

        _network_cache["network"] = load_flow_network()
    return _network_cache["network"]


def vision_prior(frame: RGBDFrame, click_uv, T_world_cam: np.ndarray | None = None, backend: str = "geometric",
                 method: str | None = None, *, n_subsets: int = 4, subset_points: int | None = None, seed: int = 0,
                 network=None, segmentation_config: GeometricSegmentationConfig | None = None,
                 fit_config: AffordanceFitConfig | None = None, sam_checkpoint: str | None = None) -> VisionPrior:
    """Click -> mask -> masked cloud -> flow network -> twist prior (see the module docstring).

    Args:
        frame: the RGB-D frame the user clicked on.
        click_uv: the clicked pixel ``(u, v)``, column and row (sub-pixel values are rounded).
        T_world_cam: the camera pose (4x4, OpenCV convention); default ``frame.T_world_cam``.
        backend: segmentation backend (``geometric``, ``oracle`` or ``sam``; see click_segmentation).
        method: affordance fit method (``linear`` or ``two_plane``); None: ``prior_from_flow``'s default.
        n_subsets: the network runs on this many disjoint random subsets of the masked points ...
        subset_points: ... of this many points each; default ``NETWORK_POINTS`` (512).
        seed: seeds the random subsets.
        network: a :class:`~screwgraph.perception.flow_network.FlowNetwork`; default the committed weights.
        segmentation_config, fit_config, sam_checkpoint: passed on to the stages.
    """
    from screwgraph.perception.affordance_prior import METHODS
    from screwgraph.perception.flow_network import NETWORK_POINTS

    if method is not None and method not in METHODS:
        raise InputError(f"unknown affordance fit method {method!r}; use one of {', '.join(METHODS)}")
    subset_points = NETWORK_POINTS if subset_points is None else subset_points
    for name, value, least in (("n_subsets", n_subsets, 1), ("subset_points", subset_points, 16)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < least:
            raise InputError(f"{name} must be an integer of at least {least}, got {value!r}")
    if T_world_cam is not None:
        T_world_cam = np.asarray(T_world_cam, dtype=float)
        if T_world_cam.shape != (4, 4) or not np.all(np.isfinite(T_world_cam)):
            raise InputError(f"T_world_cam must be a finite 4x4 matrix, got shape {T_world_cam.shape}")
        frame = replace(frame, T_world_cam=T_world_cam)
    T = np.asarray(frame.T_world_cam, dtype=float)
    click = _click(click_uv)
    timings: dict[str, float] = {}
    partial: dict = {}
    start = time.perf_counter()

    def finish(failure: str | None = None) -> VisionPrior:
        timings["total"] = time.perf_counter() - start
        return VisionPrior(click, backend, T, timings_s=timings, failure=failure, **partial)

    try:
        with limited_blas_threads(BLAS_THREADS):
            t = time.perf_counter()
            part = segment_click(frame, click[0], click[1], backend=backend, config=segmentation_config,
                                 sam_checkpoint=sam_checkpoint)
            timings["segment"] = time.perf_counter() - t
            t = time.perf_counter()
            net = _committed_network() if network is None else network
            timings["network_load"] = time.perf_counter() - t
            t = time.perf_counter()
            rng = np.random.default_rng(seed)
            cloud = masked_cloud(frame, part.mask)
            context = _context_cloud(frame, part.mask, net)
            n_context = min(int(getattr(net, "context_points", 0)), subset_points - 16) if len(context) else 0
            subsets = _subsets(len(cloud), n_subsets, subset_points - n_context, rng)
            clouds = [cloud.points_cam[s] for s in subsets]
            contexts = [context[rng.choice(len(context), n_context, replace=len(context) < n_context)]
                        for _ in subsets] if n_context else None
            points = np.concatenate(clouds)
            timings["cloud"] = time.perf_counter() - t
            partial.update(mask=part.mask, n_mask_pixels=len(cloud), grasp_point_cam=part.grasp_point_cam,
                           points_cam=points,
                           context_points_cam=np.zeros((0, 3)) if contexts is None else np.concatenate(contexts))
            t = time.perf_counter()
            flow = _predict_flow(net, clouds, contexts)
            timings["network"] = time.perf_counter() - t
            partial["flow_cam"] = flow
            t = time.perf_counter()
            kwargs = {} if method is None else {"method": method}
            fit = prior_from_flow(points, flow, T, part.grasp_point_cam, config=fit_config, **kwargs)
            timings["fit"] = time.perf_counter() - t
    except PerceptionError as error:
        return finish(str(error))
    partial.update(fit=fit, prior=fit.to_twist_prior("network"))
    return finish()


def _subsets(n_points: int, n_subsets: int, subset_points: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Disjoint random index sets of ``subset_points`` each (as many as fit, at most ``n_subsets``), or one
    set of every point if there are fewer than ``subset_points``."""
    count = max(1, min(n_subsets, n_points // subset_points))
    order = rng.permutation(n_points)[:min(n_points, count * subset_points)]
    return np.array_split(order, count)


def _context_cloud(frame: RGBDFrame, mask: np.ndarray, network) -> np.ndarray:
    """The points of the ring around ``mask`` that ``network`` was trained to see as context ((0, 3) for
    a network without context)."""
    if not getattr(network, "context_points", 0):
        return np.zeros((0, 3))
    width = float(getattr(network, "metadata", {}).get("context_ring_m", CONTEXT_RING_M))
    return masked_cloud(frame, context_ring(mask, frame.depth_m, frame.K, width)).points_cam


def _predict_flow(network, clouds_cam: list[np.ndarray], contexts_cam: list[np.ndarray] | None = None) -> np.ndarray:
    """The flow of each cloud (with its context cloud, if any), concatenated, with the network on
    :data:`NETWORK_THREADS` torch threads: in one batch when the clouds are of one size the network takes
    whole (:func:`_subsets` makes them so), else cloud by cloud."""
    import torch

    from screwgraph.perception.flow_network import NETWORK_POINTS

    threads = torch.get_num_threads()
    torch.set_num_threads(NETWORK_THREADS)
    try:
        n_context = 0 if contexts_cam is None else len(contexts_cam[0])
        if len({len(c) for c in clouds_cam}) == 1 and len(clouds_cam[0]) + n_context <= NETWORK_POINTS:
            return np.concatenate(network.predict_flow_batch(clouds_cam, contexts_cam))
        return np.concatenate([network.predict_flow(points) for points in clouds_cam])
    finally:
        torch.set_num_threads(threads)


def _click(click_uv) -> tuple[float, float]:
    """``(u, v)`` as floats; InputError unless two numbers (a non-finite or far pixel is a vision failure)."""
    try:
        u, v = (float(c) for c in click_uv)
    except (TypeError, ValueError):
        raise InputError(f"a click must be a pixel (u, v) of two numbers, got {click_uv!r}") from None
    return u, v
