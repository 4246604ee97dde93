"""Tests of the geometric perception: back-projection, click segmentation, ground-truth flow, affordance prior."""

from __future__ import annotations

import math
import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from screwgraph.errors import InputError  # noqa: E402
from screwgraph.estimation.factors.affordance_factor import TwistPrior  # noqa: E402
from screwgraph.flow_training.ground_truth_flow import (  # noqa: E402
    flow_by_moving_the_joint,
    front_flow_in_frame,
    front_mask,
)
from screwgraph.perception import PerceptionError  # noqa: E402
from screwgraph.perception.affordance_prior import (  # noqa: E402
    METHODS,
    AffordanceFitConfig,
    prior_from_flow,
)
from screwgraph.perception.click_segmentation import (  # noqa: E402
    GeometricSegmentationConfig,
    segment_click,
)
from screwgraph.perception.point_cloud import (  # noqa: E402
    context_ring,
    depth_noise_m,
    fit_plane,
    masked_cloud,
    normals_cam,
    organized_points_cam,
    pixels_from_points_cam,
    project_points_world,
    rays_cam_from_pixels,
    transform_points,
)
from screwgraph.screw import point_velocity, screw_parameters_from_twist  # noqa: E402
from screwgraph.world.cabinet import CabinetSpec, FrontSpec

# noqa: E402
from screwgraph.world.camera import SimCamera  # noqa: E402
from screwgraph.world.front_truth import front_joint_truth
from screwgraph.world.scene import (  # noqa: E402
    DEFAULT_SCENE,
    CameraPlacement,
    SceneDescription,
    build_scene,
)

SIX_KINDS = (("left", "slider", "right"), ("top", "drawer", "bottom"))


def six_kinds_scene(rng: np.random.Generator) -> SceneDescription:
    """A 2x3 cabinet with one front of every kind, of random sizes, seen from further back than the default."""
    rows = tuple(tuple(FrontSpec(f"f_{kind}", kind, width_m=float(rng.uniform(0.3, 0.42)),
                                 height_m=float(rng.uniform(0.25, 0.38))) for kind in row) for row in SIX_KINDS)
    return SceneDescription(cabinets=(CabinetSpec("cab", rows, plinth_height_m=0.1),),
                            camera=CameraPlacement((-0.7, 0.5, 1.4), (0.8, 0.0, 0.45)))


def render(desc: SceneDescription, **camera_kwargs):
    model = build_scene(desc)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    try:
        camera = SimCamera.for_scene(model, data, desc.camera, **camera_kwargs)
    except Exception as error:  # no OpenGL on this machine
        pytest.skip(f"offscreen rendering unavailable: {error}")
    with camera:
        return model, data, camera.capture()


@pytest.fixture(scope="module")
def default_view():
    return render(DEFAULT_SCENE)


@pytest.fixture(scope="module")
def six_view():
    return render(six_kinds_scene(np.random.default_rng(7)))


def handle_pixel(data, frame, front_name: str) -> tuple[float, float]:
    uv, _ = project_points_world(frame, data.site(f"{front_name}_handle").xpos[None])
    return float(uv[0, 0]), float(uv[0, 1])


def iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / (a | b).sum())


def angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(min(1.0, abs(float(a @ b)) / (np.linalg.norm(a) * np.linalg.norm(b)))))


def rotate_randomly(flow: np.ndarray, angle_deg_: float, rng: np.random.Generator) -> np.ndarray:
    """Each vector turned by ``angle_deg_`` about a random axis across it (its length kept)."""
    axis = rng.normal(size=flow.shape)
    axis -= (np.sum(axis * flow, 1) / np.maximum(np.sum(flow**2, 1), 1e-300))[:, None] * flow
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    a = math.radians(angle_deg_)
    return flow * math.cos(a) + np.cross(axis, flow) * math.sin(a)


# --- point cloud -------------------------------------------------------------------------------------


def test_back_projection_round_trips_through_pixels_and_the_world():
    rng = np.random.default_rng(0)
    K = np.array([[617.0, 0.0, 319.5], [0.0, 615.0, 239.5], [0.0, 0.0, 1.0]])
    pixels = rng.uniform([0, 0], [640, 480], (100, 2))
    depth = rng.uniform(0.3, 3.0, 100)
    points_cam = rays_cam_from_pixels(K, pixels) * depth[:, None]
    assert points_cam[:, 2] == pytest.approx(depth)
    assert np.abs(pixels_from_points_cam(K, points_cam) - pixels).max() < 1e-9
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = _rotation(rng)
    T_world_cam[:3, 3] = [0.3, -0.2, 1.4]
    points_world = transform_points(T_world_cam, points_cam)
    assert np.abs(transform_points(np.linalg.inv(T_world_cam), points_world) - points_cam).max() < 1e-12
    behind = pixels_from_points_cam(K, np.array([[0.1, 0.1, -1.0]]))
    assert np.all(np.isnan(behind))


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def test_masked_cloud_back_projects_rendered_pixels_to_the_world(default_view):
    """Rendered depth, back-projected, lands on the handle sites (within 2 cm: the bar's radius)."""
    model, data, frame = default_view
    for name in DEFAULT_SCENE.front_names():
        u, v = handle_pixel(data, frame, name)
        mask = np.zeros(frame.depth_m.shape, bool)
        mask[int(round(v)), int(round(u))] = True
        cloud = masked_cloud(frame, mask)
        assert len(cloud) == 1 and np.linalg.norm(cloud.points_world[0] - data.site(f"{name}_handle").xpos) < 0.02
        uv, depth = project_points_world(frame, cloud.points_world)
        assert np.abs(uv[0] - cloud.pixels_uv[0]).max() < 1e-6 and depth[0] == pytest.approx(cloud.points_cam[0, 2])


def test_depth_noise_and_normals_of_a_noisy_tilted_plane():
    """A plane 1.2-1.8 m away seen by a 640x480 camera, with 3 mm of depth noise: the noise estimate is
    within 10 % and the normals (over a 2-pixel baseline) within 5 deg of the plane's for 95 % of pixels."""
    K = np.array([[617.0, 0.0, 319.5], [0.0, 617.0, 239.5], [0.0, 0.0, 1.0]])
    normal = np.array([0.4, 0.2, -1.0]) / np.linalg.norm([0.4, 0.2, -1.0])  # towards the camera
    rays = rays_cam_from_pixels(K, np.stack(np.meshgrid(np.arange(640), np.arange(480)), -1).reshape(-1, 2))
    depth = (-1.5 / (rays @ normal)).reshape(480, 640)  # the plane normal . p = -1.5
    noisy = depth + np.random.default_rng(2).normal(0.0, 0.003, depth.shape)
    assert depth_noise_m(noisy) == pytest.approx(0.003, rel=0.1)
    normals = normals_cam(organized_points_cam(noisy, K), step_px=2)
    assert np.quantile(normals[10:-10, 10:-10] @ normal, 0.05) > math.cos(math.radians(5.0))


def test_context_ring_is_a_band_of_the_given_width_that_stops_at_depth_steps():
    """A 1 m flat wall seen by fx = 500 px: a 5 cm ring is 25 px wide. Right of the mask the wall steps 0.5 m
    back, which is not the part's surroundings."""
    K = np.array([[500.0, 0.0, 159.5], [0.0, 500.0, 119.5], [0.0, 0.0, 1.0]])
    depth = np.ones((240, 320), np.float32)
    depth[:, 200:] = 1.5
    depth[0:5] = 0.0  # no depth
    mask = np.zeros_like(depth, bool)
    mask[80:160, 100:180] = True
    ring = context_ring(mask, depth, K, 0.05)
    assert not (ring & mask).any()
    rows, cols = np.nonzero(ring)
    assert cols.min() == 75 and rows.min() == 55 and rows.max() == 184  # 25 px left, above and below
    assert cols.max() == 199, "nothing behind the depth step at column 200"
    assert not ring[:5].any()
    assert ring[120, 76] and not ring[120, 74] and ring[58, 140] and not ring[40, 140]
    assert not context_ring(np.zeros_like(mask), depth, K, 0.05).any()
    with pytest.raises(InputError, match="depth image's shape"):
        context_ring(mask[:10], depth, K, 0.05)
    with pytest.raises(InputError, match="width must be positive"):
        context_ring(mask, depth, K, 0.0)


def test_plane_fit_ignores_points_standing_off_the_plane():
    rng = np.random.default_rng(1)
    normal = np.array([0.3, -0.2, 0.93]) / np.linalg.norm([0.3, -0.2, 0.93])
    basis = np.linalg.svd(normal[None])[2][1:]
    points = rng.uniform(-0.2, 0.2, (500, 2)) @ basis + 1.5 * normal
    points[:100] += 0.05 * normal  # a handle, 5 cm proud of the panel
    plane = fit_plane(points, inlier_m=0.005)
    assert angle_deg(plane.normal, normal) < 0.1
    assert abs(plane.signed_distance(points[200:])).max() < 1e-3


# --- click segmentation ------------------------------------------------------------------------------


def test_oracle_mask_is_the_clicked_fronts_pixels(default_view):
    model, data, frame = default_view
    for name in DEFAULT_SCENE.front_names():
        part = segment_click(frame, *handle_pixel(data, frame, name), backend="oracle")
        assert np.array_equal(part.mask, front_mask(model, frame, name)), name
        assert np.linalg.norm(transform_points(frame.T_world_cam, part.grasp_point_cam[None])[0]
                              - data.site(f"{name}_handle").xpos) < 0.02


@pytest.mark.parametrize("name", DEFAULT_SCENE.front_names())
def test_geometric_mask_of_a_click_on_the_handle_matches_the_oracle(default_view, name):
    """IoU >= 0.9 (measured 0.95-0.98; what it misses are the panel's edge faces, 1-3 px wide)."""
    model, data, frame = default_view
    part = segment_click(frame, *handle_pixel(data, frame, name))
    score = iou(part.mask, front_mask(model, frame, name))
    print(f"default scene, {name}: IoU {score:.3f}")
    assert score >= 0.9


def test_geometric_masks_of_every_front_kind_match_the_oracle(six_view):
    """Fronts of different heights side by side, seen from further away; IoU >= 0.85 (measured >= 0.92)."""
    model, data, frame = six_view
    for kind in sum(SIX_KINDS, ()):
        name = f"f_{kind}"
        score = iou(segment_click(frame, *handle_pixel(data, frame, name)).mask, front_mask(model, frame, name))
        print(f"six-kinds scene, {name}: IoU {score:.3f}")
        assert score >= 0.85, name


def test_geometric_mask_survives_noisy_depth():
    """2 mm depth noise at 1 m (4.5 mm at the fronts, more than a D435's) hides the 3 mm gaps in depth;
    the gaps' dark lines in colour still separate the fronts (IoU measured 0.94-0.98)."""
    model, data, frame = render(DEFAULT_SCENE, depth_noise_std_at_1m_m=0.002, rng=np.random.default_rng(3))
    for name in DEFAULT_SCENE.front_names():
        score = iou(segment_click(frame, *handle_pixel(data, frame, name)).mask, front_mask(model, frame, name))
        assert score >= 0.85, (name, score)


def _whole_image_roi(frame, *args):
    h, w = frame.depth_m.shape
    return 0, h, 0, w


@pytest.mark.parametrize("roi", ["scanned", "tiny"])
def test_mask_in_a_region_of_interest_is_the_whole_images_mask(default_view, six_view, monkeypatch, roi):
    """The geometric mask works on a crop around the click (that is what makes it fast); the crop must
    not change the mask: the same as with the whole image, whether the crop comes from the row and column
    scans (one pass, a fraction of the image) or starts as the seed window and has to grow."""
    from screwgraph.perception import segmentation_crop

    cases = [(default_view, name) for name in DEFAULT_SCENE.front_names()]
    cases += [(six_view, f"f_{kind}") for kind in sum(SIX_KINDS, ())]
    reference = {}
    with monkeypatch.context() as patch:
        patch.setattr(segmentation_crop, "_initial_roi", _whole_image_roi)
        for (_model, data, frame), name in cases:
            reference[name] = segment_click(frame, *handle_pixel(data, frame, name)).mask
    if roi == "tiny":
        monkeypatch.setattr(segmentation_crop, "_initial_roi",
                            lambda frame, plane, tol, click, window, guard, cfg:
                            (window[0].start, window[0].stop, window[1].start, window[1].stop))
    crops = []
    original_crop = segmentation_crop._Crop

    class RecordingCrop(original_crop):
        def __init__(self, frame, box):
            crops.append(box)
            super().__init__(frame, box)

    monkeypatch.setattr(segmentation_crop, "_Crop", RecordingCrop)
    for (_model, data, frame), name in cases:
        crops.clear()
        mask = segment_click(frame, *handle_pixel(data, frame, name)).mask
        assert np.array_equal(mask, reference[name]), (name, roi)
        v0, v1, u0, u1 = crops[-1]
        assert (v1 - v0) * (u1 - u0) < 0.6 * mask.size, (name, crops[-1])  # the crop is not the whole image
        if roi == "tiny":
            assert len(crops) >= 3, name  # the seed window, a tiny crop, at least one regrown one


def test_bad_clicks_raise_perception_errors_that_say_what_was_wrong(default_view):
    model, data, frame = default_view
    h, w = frame.depth_m.shape
    with pytest.raises(PerceptionError, match=r"outside the 640x480 image"):
        segment_click(frame, w + 5, 10)
    with pytest.raises(PerceptionError, match=r"outside"):
        segment_click(frame, float("nan"), 10)
    assert frame.depth_m[2, 2] == 0  # the sky above the floor's far edge
    with pytest.raises(PerceptionError, match=r"no valid depth at the click \(u, v\) = \(2, 2\)"):
        segment_click(frame, 2, 2)
    floor = (600, 450)
    assert frame.segmentation[floor[1], floor[0]] == -1 and frame.depth_m[floor[1], floor[0]] > 0
    with pytest.raises(PerceptionError, match=r"horizontal surface \(the floor: 0.00 m high"):
        segment_click(frame, *floor)
    with pytest.raises(PerceptionError, match=r"on the background \(segmentation id -1\)"):
        segment_click(frame, *floor, backend="oracle")
    with pytest.raises(PerceptionError, match=r"is empty: \d+ pixels with depth, fewer than"):
        segment_click(frame, *handle_pixel(data, frame, "front_a"),
                      config=GeometricSegmentationConfig(min_pixels=10**6))
    no_segmentation = type(frame)(frame.rgb, frame.depth_m, frame.K, frame.T_world_cam, None)
    with pytest.raises(PerceptionError, match="no segmentation image"):
        segment_click(no_segmentation, *handle_pixel(data, frame, "front_a"), backend="oracle")


def test_unavailable_backends_raise_input_errors(default_view):
    _, data, frame = default_view
    click = handle_pixel(data, frame, "front_a")
    with pytest.raises(InputError, match="unknown segmentation backend 'magic'"):
        segment_click(frame, *click, backend="magic")
    with pytest.raises(InputError, match="segment_anything|sam_checkpoint"):
        segment_click(frame, *click, backend="sam")
    with pytest.raises(InputError, match="segment_anything|sam_checkpoint"):
        segment_click(frame, *click, backend="sam", sam_checkpoint="/nonexistent/sam_vit_b.pth")


# --- ground-truth flow -------------------------------------------------------------------------------


def test_ground_truth_flow_matches_moving_the_joint_and_opens_the_front(six_view):
    model, data, frame = six_view
    for kind in sum(SIX_KINDS, ()):
        flow = front_flow_in_frame(model, data, frame, f"f_{kind}")
        points_world = transform_points(frame.T_world_cam, flow.points_cam)
        flow_world = flow.flow_cam @ frame.T_world_cam[:3, :3].T
        moved = flow_by_moving_the_joint(model, data, f"f_{kind}", points_world)
        assert np.abs(moved - flow_world).max() < 1e-3, kind  # finite increment of 1e-5
        assert np.linalg.norm(flow.flow_cam, axis=1).max() == pytest.approx(1.0)
        if kind != "slider":  # every other front first moves its handle out of the panel
            site = data.site(f"f_{kind}_handle")
            nearest = np.argmin(np.linalg.norm(points_world - site.xpos, axis=1))
            assert flow_world[nearest] @ site.xmat.reshape(3, 3)[:, 2] > 0, kind


# --- affordance prior --------------------------------------------------------------------------------


def fit_errors(fit, truth) -> tuple[float, float | None]:
    """Axis direction error (deg) and, for a revolute joint, the axis's distance from the true one (m)."""
    screw = screw_parameters_from_twist(fit.twist_world)
    error_deg = angle_deg(screw.axis_direction, truth.axis_direction_world)
    if truth.axis_point_world is None or screw.axis_point is None:
        return error_deg, None
    offset = screw.axis_point - truth.axis_point_world
    offset -= (offset @ truth.axis_direction_world) * truth.axis_direction_world
    return error_deg, float(np.linalg.norm(offset))


def front_problem(model, data, frame, name):
    flow = front_flow_in_frame(model, data, frame, name)
    grasp = flow.points_cam[np.argmin(np.abs(flow.pixels_uv - np.round(handle_pixel(data, frame, name))).sum(1))]
    return flow, grasp, front_joint_truth(model, data, name)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", sum(SIX_KINDS, ()))
def test_prior_from_ground_truth_flow_has_the_right_type_and_axis(six_view, kind, method):
    """Axis error < 2 deg (measured <= 0.2 deg); the hinge within 5 mm (linear, measured 0) or, for the
    paper's method, within 3 cm: its planes meet on the panel's front face, a panel thickness (18 mm) plus
    the air gap in front of the hinge."""
    model, data, frame = six_view
    flow, grasp, truth = front_problem(model, data, frame, f"f_{kind}")
    fit = prior_from_flow(flow.points_cam, flow.flow_cam, frame.T_world_cam, grasp, method=method)
    error_deg, offset_m = fit_errors(fit, truth)
    print(f"{kind} {method}: axis error {error_deg:.3f} deg, hinge offset {offset_m}")
    assert fit.joint_type is truth.joint_type
    assert error_deg < 2.0
    if offset_m is not None:
        assert offset_m < (0.005 if method == "linear" else 0.03)
    # Oriented like the truth: +theta moves the grasp point where the front opens.
    grasp_world = transform_points(frame.T_world_cam, grasp[None])[0]
    true_velocity = (truth.axis_direction_world if truth.axis_point_world is None
                     else np.cross(truth.axis_direction_world, grasp_world - truth.axis_point_world))
    assert point_velocity(fit.twist_world, grasp_world) @ true_velocity > 0
    prior = fit.to_twist_prior()
    assert isinstance(prior, TwistPrior) and prior.joint_type is truth.joint_type


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("kind", sum(SIX_KINDS, ()))
def test_prior_tolerates_20_deg_of_flow_noise(six_view, kind, method):
    """200 points (a network's subsample), each flow vector turned by 20 deg: the type stays right and the
    axis within 8 deg (linear: over 20 draws per kind the worst was 5 deg; the median 1-2 deg)."""
    model, data, frame = six_view
    flow, grasp, truth = front_problem(model, data, frame, f"f_{kind}")
    rng = np.random.default_rng(11)
    pick = rng.choice(len(flow.points_cam), 200, replace=False)
    noisy = rotate_randomly(flow.flow_cam[pick], 20.0, rng)
    fit = prior_from_flow(flow.points_cam[pick], noisy, frame.T_world_cam, grasp, method=method)
    error_deg, _ = fit_errors(fit, truth)
    print(f"{kind} {method}: 20 deg noise, 200 points: axis error {error_deg:.2f} deg")
    assert fit.joint_type is truth.joint_type
    assert error_deg < 8.0


@pytest.mark.parametrize("method", METHODS)
def test_covariance_is_symmetric_positive_definite_and_shrinks_with_more_points(six_view, method):
    model, data, frame = six_view
    flow, grasp, _ = front_problem(model, data, frame, "f_left")
    rng = np.random.default_rng(5)
    traces = []
    for n in (100, 1000, 8000):
        pick = rng.choice(len(flow.points_cam), n, replace=False)
        fit = prior_from_flow(flow.points_cam[pick], rotate_randomly(flow.flow_cam[pick], 20.0, rng),
                              frame.T_world_cam, grasp, method=method)
        for cov in (fit.covariance_world, fit.covariance_cam):
            assert np.allclose(cov, cov.T, atol=1e-12) and np.linalg.eigvalsh(cov).min() > 0
        assert np.linalg.eigvalsh(fit.covariance_world).min() >= 0.99 * AffordanceFitConfig().sigma_floor**2
        traces.append(np.trace(fit.covariance_world))
    assert traces[0] > traces[1] > traces[2]


def test_covariance_matches_the_spread_of_repeated_fits(six_view):
    """The linear fit's predicted std of the hinge direction is within a factor 1.6 of the spread over 30
    noisy draws."""
    model, data, frame = six_view
    flow, grasp, _ = front_problem(model, data, frame, "f_right")
    rng = np.random.default_rng(8)
    config = AffordanceFitConfig(sigma_floor=1e-9)  # compare the data's part alone
    omegas, predicted = [], []
    for _ in range(30):
        pick = rng.choice(len(flow.points_cam), 300, replace=False)
        fit = prior_from_flow(flow.points_cam[pick], rotate_randomly(flow.flow_cam[pick], 20.0, rng),
                              frame.T_world_cam, grasp, method="linear", config=config)
        omegas.append(fit.twist_cam[:3])
        predicted.append(np.trace(fit.covariance_cam[:3, :3]))
    spread = math.sqrt(np.sum(np.var(omegas, axis=0)))
    assert 1 / 1.6 < math.sqrt(np.mean(predicted)) / spread < 1.6


def test_click_to_prior_on_the_default_cabinet(default_view):
    """The whole geometric chain: click the handle, mask the front, fit its (true) flow with the default
    method; axis < 2 deg."""
    model, data, frame = default_view
    for name in DEFAULT_SCENE.front_names():
        part = segment_click(frame, *handle_pixel(data, frame, name))
        flow = front_flow_in_frame(model, data, frame, name, mask=part.mask)
        fit = prior_from_flow(flow.points_cam, flow.flow_cam, frame.T_world_cam, part.grasp_point_cam)
        truth = front_joint_truth(model, data, name)
        assert fit.joint_type is truth.joint_type, name
        assert fit_errors(fit, truth)[0] < 2.0, name


def test_prior_rejects_bad_input():
    points = np.random.default_rng(0).normal(size=(50, 3)) + [0, 0, 2]
    with pytest.raises(InputError, match="unknown affordance fit method"):
        prior_from_flow(points, points, np.eye(4), points[0], method="guess")
    with pytest.raises(InputError, match=r"must both be \(N, 3\)"):
        prior_from_flow(points, points[:10], np.eye(4), points[0])
    with pytest.raises(InputError, match="4x4 rigid transform"):
        prior_from_flow(points, points, np.eye(3), points[0])
    with pytest.raises(PerceptionError, match="at least 10 points"):
        prior_from_flow(points[:5], points[:5], np.eye(4), points[0])
    with pytest.raises(PerceptionError, match="the flow is zero at every point"):
        prior_from_flow(points, np.zeros_like(points), np.eye(4), points[0])


def test_revolute_jacobian_matches_numerical_derivatives():
    """The Gauss-Newton Jacobian of ``r_i = f_i - omega x (p_i - q)``, at random points, near omega = 0
    and at a large rate; central differences with step 1e-6 agree to 1e-6."""
    from screwgraph.perception.rigid_flow_field import revolute_jacobian as _revolute_jacobian

    rng = np.random.default_rng(4)
    points, flow = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    for omega in (rng.normal(size=3), 1e-7 * rng.normal(size=3), 50.0 * rng.normal(size=3)):
        q = rng.normal(size=3)
        J, E = _revolute_jacobian(points, omega, q)

        def residual(theta, omega=omega, q=q, E=E):
            w, y = omega + theta[:3], theta[3:]
            return (flow - np.cross(w, points - (q + E @ y))).ravel()

        numerical = np.column_stack([(residual(h) - residual(-h)) / 2e-6 for h in 1e-6 * np.eye(5)])
        assert np.abs(J.reshape(-1, 5) - numerical).max() < 1e-6 * max(1.0, np.abs(omega).max())


def _looking_down_at_a_plane(height_m: float):
    """A 64 x 48 frame of a camera 1 m above a horizontal plane at ``height_m``, looking straight down."""
    from screwgraph.robot_interface import RGBDFrame

    K = np.array([[60.0, 0.0, 32.0], [0.0, 60.0, 24.0], [0.0, 0.0, 1.0]])
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = np.diag([1.0, -1.0, -1.0])  # optical axis (z) pointing down
    T_world_cam[2, 3] = height_m + 1.0
    rgb = np.full((48, 64, 3), 180, np.uint8)
    return RGBDFrame(rgb, np.ones((48, 64)), K, T_world_cam, None)


def test_only_a_low_horizontal_plane_is_refused_as_the_floor():
    with pytest.raises(PerceptionError, match=r"horizontal surface \(the floor: 0.05 m high"):
        segment_click(_looking_down_at_a_plane(0.05), 32, 24)
    # An oven door or flap opened towards horizontal, 0.5 m up, is a part to click on.
    mask = segment_click(_looking_down_at_a_plane(0.5), 32, 24).mask
    assert mask.sum() > 0.9 * mask.size


def test_limited_blas_threads_sets_one_thread_inside_and_restores_the_count():
    import importlib

    importlib.import_module("scipy.linalg")  # loads scipy's OpenBLAS too

    from screwgraph.perception.blas_threads import (
        limited_blas_threads,
        openblas_libraries,
        set_blas_threads,
    )

    libraries = openblas_libraries()
    if not libraries:
        pytest.skip("no OpenBLAS loaded in this process (numpy or scipy built against another BLAS)")
    before = [get() for _, _, get in libraries]
    set_blas_threads(2)
    try:
        with limited_blas_threads(1):
            assert [get() for _, _, get in libraries] == [1] * len(libraries)
        assert [get() for _, _, get in libraries] == [2] * len(libraries)
        with pytest.raises(RuntimeError), limited_blas_threads(1):
            raise RuntimeError("restored on errors too")
        assert [get() for _, _, get in libraries] == [2] * len(libraries)
    finally:
        for (_, set_threads, _), threads in zip(libraries, before):
            set_threads(threads)
