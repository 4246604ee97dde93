"""Tests of the articulation-flow network: its training data (ground-truth flow against finite differences in
MuJoCo), the network's size and normalisation wrapper, a tiny training run, and the committed weights."""

from __future__ import annotations

import importlib.util
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from screwgraph.errors import InputError  # noqa: E402
from screwgraph.flow_training.dataset_files import load_dataset, save_dataset, stack_samples  # noqa: E402
from screwgraph.flow_training.flow_dataset import KIND_NAMES, FlowDatasetConfig  # noqa: E402
from screwgraph.flow_training.random_front_views import FrontViewRenderer, generate_samples  # noqa: E402
from screwgraph.perception.articulation_flow import normalise_points  # noqa: E402
from screwgraph.world.cabinet import CabinetSpec, FrontSpec

  # noqa: E402

needs_torch = pytest.mark.skipif(importlib.util.find_spec("torch") is None,
                                 reason="PyTorch is not installed (pip install torch==2.13.0, the CPU wheel)")

#: Seed of the fresh cabinets for the committed-weights check; training used the streams [0, i],
#: [10000, i] (validation) and [20000, i] (the unseen test), so these cabinets were never seen.
FRESH_SEED = 31337
#: The committed weights reach a mean cosine similarity of 0.89 on 1000 views of unseen cabinets (see
#: results/flow-training/log.json; 0.92 on these 24); sliders and the doors they look like cap it at ~0.75.
#: 24 views vary by about +-0.05, so 0.7 fails only if the network is really broken.
COMMITTED_MIN_COSINE = 0.7


@pytest.fixture(scope="module")
def renderer():
    """A 2 x 2 cabinet with a left door, a top flap, a drawer and a sliding door."""
    size = dict(width_m=0.4, height_m=0.35)
    cabinet = CabinetSpec(name="cab", rows=(
        (FrontSpec("f_left", "left", **size), FrontSpec("f_slider", "slider", **size)),
        (FrontSpec("f_drawer", "drawer", **size), FrontSpec("f_top", "top", **size))))
    with FrontViewRenderer(cabinet, FlowDatasetConfig(depth_noise_at_1m_m=(0.002, 0.002), p_mask_leak=0.0)) as r:
        yield r


def finite_difference_flow_cam(renderer, sample, front: str, eps: float = 1e-6) -> np.ndarray:
    """Displacement per joint increment of the sample's points, moved rigidly with the front in MuJoCo."""
    model, data = renderer.model, renderer.data
    body = model.body(front).id
    p_world = sample.points_cam.astype(float) @ sample.T_world_cam[:3, :3].T + sample.T_world_cam[:3, 3]
    p_body = (p_world - data.xpos[body]) @ data.xmat[body].reshape(3, 3)
    scratch = mujoco.MjData(model)
    scratch.qpos[:] = data.qpos
    scratch.qpos[renderer.joint_qpos_adr(front)] += eps
    mujoco.mj_kinematics(model, scratch)
    p_world_moved = p_body @ scratch.xmat[body].reshape(3, 3).T + scratch.xpos[body]
    return (p_world_moved - p_world) / eps @ sample.T_world_cam[:3, :3]


@pytest.mark.parametrize("front,state", [("f_left", 0.4), ("f_top", 0.0), ("f_drawer", 0.1), ("f_slider", 0.05)])
def test_dataset_flow_matches_finite_differences_of_the_joint(renderer, front, state):
    sample = renderer.sample(np.random.default_rng(3), target=front, target_state=state)
    assert sample is not None, "the front should be in view"
    part = sample.is_part
    assert part.sum() == 384 and np.all(part[:384]), "the part's points come first, then 128 context points"
    np.testing.assert_array_equal(sample.flow_cam[~part], 0.0)
    fd = finite_difference_flow_cam(renderer, sample, front)[part]
    fd_normalised = fd / np.linalg.norm(fd, axis=1).max()
    # eps = 1e-6 rad or m: the finite difference is exact to ~1e-6 of the flow; float32 storage adds ~1e-7.
    np.testing.assert_allclose(sample.flow_cam[part], fd_normalised, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(fd, axis=1).max(), sample.flow_scale, rtol=1e-5)
    assert sample.revolute == (KIND_NAMES[sample.kind] in ("left", "right", "top", "bottom"))
    assert sample.joint_state == pytest.approx(state)


def test_dataset_sample_points_lie_on_the_target_front_in_the_camera_frame(renderer):
    sample = renderer.sample(np.random.default_rng(4), target="f_drawer", target_state=0.0)
    assert sample.points_cam.shape == (512, 3) and sample.flow_cam.shape == (512, 3)
    assert np.all(sample.points_cam[:, 2] > 0.3), "points are in front of the camera (OpenCV z forward)"
    part = sample.is_part
    # A closed drawer opens towards the viewer, i.e. against the camera's z axis.
    assert np.mean(sample.flow_cam[part, 2]) < -0.2
    np.testing.assert_allclose(np.linalg.norm(sample.flow_cam[part], axis=1), 1.0, atol=1e-5)


def test_dataset_mask_may_leak_into_a_closed_neighbour_whose_points_do_not_move(renderer):
    leaky = FrontViewRenderer(renderer.cabinet, FlowDatasetConfig(p_mask_leak=1.0))
    try:
        sample = leaky.sample(np.random.default_rng(4), target="f_left", target_state=0.0)
        model = leaky.model
        seen = {int(model.geom_bodyid[g]) for g in range(model.ngeom)}
        assert model.body("f_slider").id in seen
    finally:
        leaky.close()
    part, moving = sample.is_part, np.linalg.norm(sample.flow_cam, axis=1) > 0
    # A closed left door's points all move (a little near the hinge); the leaked neighbour's do not.
    assert 0 < np.sum(part & ~moving) < part.sum() and not np.any(moving & ~part)
    assert np.max(np.linalg.norm(sample.flow_cam, axis=1)) == pytest.approx(1.0, abs=1e-6)
    with pytest.raises(InputError, match="p_mask_leak"):
        FlowDatasetConfig(p_mask_leak=1.5)


def test_dataset_face_only_mask_leaves_the_panel_edges_to_the_context(renderer):
    """An open door seen from the front: with ``p_mask_face_only`` = 1 no mask point lies behind the face
    (depth without noise here), and the panel's edge, seen beside it, is in the context ring."""
    from screwgraph.flow_training.training_masks import FACE_BEHIND_M

    config = FlowDatasetConfig(p_mask_face_only=1.0, p_mask_leak=0.0, depth_noise_at_1m_m=(0.0, 0.0))
    with FrontViewRenderer(renderer.cabinet, config) as face_only:
        counts = []
        for seed in range(6):
            sample = face_only.sample(np.random.default_rng(seed), target="f_left", target_state=0.6)
            if sample is None:
                continue
            point, normal = face_only.front_face_cam(face_only.cabinet.fronts[0], sample.T_world_cam)
            if -point @ normal <= 0:
                continue  # the camera sees the door's back: the filter is not applied
            behind = (sample.points_cam.astype(float) - point) @ normal
            assert np.all(behind[sample.is_part] >= -FACE_BEHIND_M - 1e-4)
            counts.append(np.sum(~sample.is_part & (behind < -FACE_BEHIND_M) & (behind > -0.02)))
    assert counts and max(counts) > 0, "some view shows the door's edge in the context"


def test_dataset_context_points_surround_the_front_within_the_ring(renderer):
    from scipy.spatial import cKDTree

    sample = renderer.sample(np.random.default_rng(4), target="f_left", target_state=0.0)
    part, context = sample.points_cam[sample.is_part], sample.points_cam[~sample.is_part]
    distance = cKDTree(part).query(context)[0]
    width = renderer.config.context_ring_m
    # Within the ring's 3-D limit (plus the depth noise and the gaps between the subsampled part points),
    # and not all on the front's outline: the ring is a band, not a line.
    assert np.all(distance <= 2 * width + 0.02) and np.median(distance) > 0.005
    no_context = FrontViewRenderer(renderer.cabinet, FlowDatasetConfig(context_fraction=0.0))
    try:
        assert no_context.sample(np.random.default_rng(4), target="f_left").is_part.all()
    finally:
        no_context.close()


def test_random_samples_cover_every_front_kind_and_round_trip_through_npz(tmp_path):
    samples = generate_samples(5, 48, FlowDatasetConfig(n_points=64, samples_per_cabinet=8))
    kinds = {KIND_NAMES[s.kind] for s in samples}
    assert len(kinds) >= 4, f"48 views of 6 random cabinets should show most kinds, got {kinds}"
    for s in samples:
        assert np.max(np.linalg.norm(s.flow_cam, axis=1)) == pytest.approx(1.0, abs=1e-6)
    path = save_dataset(samples, tmp_path / "d.npz", FlowDatasetConfig(n_points=64), seed=5)
    loaded = load_dataset(tmp_path)
    np.testing.assert_array_equal(loaded["points_cam"], stack_samples(samples)["points_cam"])
    assert path.exists() and len(loaded["kind"]) == 48


def test_normalise_points_centres_and_scales_into_the_unit_ball():
    points = np.random.default_rng(0).normal([0.2, -0.1, 1.5], 0.1, (100, 3))
    norm, centre, scale = normalise_points(points)
    np.testing.assert_allclose(norm.mean(axis=0), 0.0, atol=1e-12)
    assert np.linalg.norm(norm, axis=1).max() == pytest.approx(1.0)
    np.testing.assert_allclose(norm * scale + centre, points)
    with pytest.raises(InputError, match="no extent"):
        normalise_points(np.ones((5, 3)))
    with pytest.raises(InputError, match="NaN"):
        normalise_points(np.full((5, 3), np.nan))


@needs_torch
def test_flow_network_has_100k_to_150k_parameters_and_per_point_output():
    import torch

    from screwgraph.perception.flow_network import FlowNetwork, parameter_count

    network = FlowNetwork().eval()
    assert 100_000 <= parameter_count(network) <= 150_000
    with torch.no_grad():
        assert network(torch.randn(2, 512, 3)).shape == (2, 512, 3)
        assert network(torch.randn(1, 100, 3)).shape == (1, 100, 3)


@needs_torch
def test_predict_flow_is_finite_and_unchanged_by_translating_or_scaling_the_points():
    from screwgraph.perception.flow_network import FlowNetwork

    network = FlowNetwork().eval()
    rng = np.random.default_rng(1)
    points_cam = rng.uniform([-0.2, -0.2, 1.0], [0.2, 0.2, 1.02], (300, 3))
    flow = network.predict_flow(points_cam)
    assert flow.shape == (300, 3) and np.all(np.isfinite(flow))
    # The wrapper centres and scales the cloud, so a shift or a change of distance changes nothing but
    # float32 rounding (about 1e-6 of the unit-ball coordinates).
    np.testing.assert_allclose(network.predict_flow(points_cam + [0.3, -0.1, 0.5]), flow, atol=1e-4)
    np.testing.assert_allclose(network.predict_flow(points_cam * 1.7), flow, atol=1e-4)
    big = rng.uniform([-0.2, -0.2, 1.0], [0.2, 0.2, 1.02], (1500, 3))  # subsampled, then interpolated back
    flow_big = network.predict_flow(big)
    assert flow_big.shape == (1500, 3) and np.all(np.isfinite(flow_big))
    with pytest.raises(InputError, match="N >= 16"):
        network.predict_flow(points_cam[:5])


@needs_torch
def test_tiny_training_run_decreases_the_loss():
    import torch

    from screwgraph.flow_training.flow_loss import flow_loss
    from screwgraph.flow_training.train_flow import (
        PreparedData,
        TrainConfig,
        train_flow_network,
    )
    from screwgraph.perception.flow_network import FlowNetwork

    torch.set_num_threads(1)
    data = PreparedData(stack_samples(generate_samples(7, 16, FlowDatasetConfig(n_points=256))))

    def loss_with_batch_statistics(network) -> float:
        # Batch norm in training mode (statistics of this batch): after 6 steps the running averages that
        # evaluation mode uses have not settled yet, and they are not what this test is about.
        with torch.no_grad():
            return float(flow_loss(network.train()(data.points, data.geometry), data.flow))

    torch.manual_seed(0)
    before = loss_with_batch_statistics(FlowNetwork())
    network, history = train_flow_network(data, data, TrainConfig(epochs=3, batch_size=8, learning_rate=3e-3),
                                          log=lambda s: None)
    assert len(history) == 3
    assert history[-1]["train_loss"] < history[0]["train_loss"]
    after = loss_with_batch_statistics(network)
    assert after < before, f"loss {before:.3f} -> {after:.3f}"


@needs_torch
def test_saved_weights_load_back_with_the_same_predictions(tmp_path):
    from screwgraph.perception.flow_network import (
        FlowNetwork,
        load_flow_network,
        save_flow_network,
    )

    network = FlowNetwork(part_indicator=True, context_points=100).eval()
    path = save_flow_network(network, tmp_path / "w.pt", {"note": "test"})
    loaded = load_flow_network(path)
    rng = np.random.default_rng(2)
    points, context = rng.normal(0.0, 0.1, (200, 3)) + [0, 0, 1], rng.normal(0.0, 0.2, (100, 3)) + [0, 0, 1.1]
    # Weights are stored in half precision (3 significant digits) to keep the committed file small.
    np.testing.assert_allclose(loaded.predict_flow_batch([points], [context])[0],
                               network.predict_flow_batch([points], [context])[0], atol=0.02)
    assert loaded.metadata == {"note": "test", "part_indicator": True, "context_points": 100}
    assert loaded.part_indicator and loaded.context_points == 100
    with pytest.raises(InputError, match="no flow-network weights"):
        load_flow_network(tmp_path / "missing.pt")


@needs_torch
def test_committed_weights_predict_the_flow_of_unseen_cabinets():
    from screwgraph.flow_training.train_flow import evaluate_on_unseen_cabinets
    from screwgraph.perception.flow_network import (
        DEFAULT_WEIGHTS_PATH,
        load_flow_network,
        predict_flow,
    )

    if not DEFAULT_WEIGHTS_PATH.is_file():
        pytest.skip(f"no committed weights at {DEFAULT_WEIGHTS_PATH}; "
                    "train them with python -m screwgraph.flow_training.train_flow --out <that path>")
    evaluation = evaluate_on_unseen_cabinets(load_flow_network(), FRESH_SEED, 24)
    assert evaluation.cosine_mean > COMMITTED_MIN_COSINE, evaluation.line()
    points_cam = np.random.default_rng(0).uniform([-0.2, -0.2, 1.0], [0.2, 0.2, 1.02], (700, 3))
    assert predict_flow(points_cam).shape == (700, 3)  # the module-level wrapper loads the same weights


@needs_torch
def test_predict_flow_batch_equals_one_cloud_at_a_time():
    from screwgraph.perception.flow_network import NETWORK_POINTS, FlowNetwork

    network = FlowNetwork().eval()
    rng = np.random.default_rng(3)
    clouds = [rng.uniform([-0.2, -0.2, 1.0], [0.2, 0.2, 1.02], (300, 3)) + rng.normal(0, 0.3, 3) for _ in range(3)]
    batch = network.predict_flow_batch(clouds)
    for cloud, flow in zip(clouds, batch):
        np.testing.assert_allclose(flow, network.predict_flow(cloud), atol=1e-5)
    assert network.predict_flow_batch([]) == []
    with pytest.raises(InputError, match="one size"):
        network.predict_flow_batch([clouds[0], clouds[1][:200]])
    with pytest.raises(InputError, match="one size"):
        network.predict_flow_batch([rng.normal(size=(NETWORK_POINTS + 1, 3))])


@needs_torch
def test_predict_flow_batch_with_context_marks_it_and_returns_the_part_flow_only():
    import torch

    from screwgraph.perception.articulation_flow import normalise_points
    from screwgraph.perception.flow_network import FlowNetwork

    torch.manual_seed(0)
    network = FlowNetwork(part_indicator=True, context_points=64).eval()
    rng = np.random.default_rng(5)
    part = [rng.uniform([-0.2, -0.2, 1.0], [0.2, 0.2, 1.02], (192, 3)) for _ in range(2)]
    context = [rng.uniform([-0.3, -0.3, 1.0], [0.3, 0.3, 1.05], (64, 3)) for _ in range(2)]
    flow = network.predict_flow_batch(part, context)
    assert [f.shape for f in flow] == [(192, 3), (192, 3)]
    # The same as one forward pass over part and context normalised together, context marked 0.
    both = torch.as_tensor(normalise_points(np.vstack([part[0], context[0]]))[0], dtype=torch.float32)[None]
    with torch.no_grad():
        direct = network(both, is_part=torch.arange(256)[None] < 192)[0, :192].numpy()
    np.testing.assert_allclose(flow[0], direct, atol=1e-5)
    # The indicator is an input: marking the context as part changes the part's flow.
    with torch.no_grad():
        unmarked = network(both)[0, :192].numpy()
    # (An untrained network's output moves little; float32 round-off is ~1e-7.)
    assert np.abs(unmarked - direct).max() > 2e-5
    with pytest.raises(InputError, match="one context cloud per part cloud"):
        network.predict_flow_batch(part, context[:1])
    with pytest.raises(InputError, match="trained with context"):
        FlowNetwork().eval().predict_flow_batch(part, context)
    with pytest.raises(InputError, match="needs part_indicator"):
        FlowNetwork(part_indicator=False, context_points=10)


@needs_torch
def test_farthest_point_sampling_in_numpy_picks_the_same_points_as_torch():
    import torch

    from screwgraph.perception.pointnet_layers import (
        _farthest_point_sampling_torch,
        farthest_point_sampling,
    )

    rng = np.random.default_rng(4)
    for shape, m in (((1, 512, 3), 128), ((3, 128, 3), 32), ((2, 40, 3), 16)):
        xyz = torch.as_tensor(rng.normal(size=shape), dtype=torch.float32)
        assert torch.equal(farthest_point_sampling(xyz, m), _farthest_point_sampling_torch(xyz, m))
    small = torch.zeros(1, 10, 3)
    assert torch.equal(farthest_point_sampling(small, 16), torch.arange(10)[None])
