"""The hand-guiding study on real recordings (``../shared/data/real``, tum-vision/articulation, BSD-3).

No ground truth is stored with these tracks, so the *pseudo ground truth* of each is a Sturm-style
circle or line fitted to the positions of its whole opening segment (the samples up to the farthest
point from the start); every number on this data is relative to that fit. The position noise given to
the estimators is the RMS residual of that fit (at least 0.5 mm); the rotation noise of the 6-D
kitchen tracks is taken as 2 degrees (marker tracking; not measurable without ground truth).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from screwgraph.errors import InputError
from screwgraph.estimation.geometric_fits import fit_circle, fit_line
from screwgraph.experiments import hand_guiding_scoring as scoring
from screwgraph.noise_profile import MeasurementNoise
from screwgraph.screw import JointType
from screwgraph.synthetic import JointTruth
from screwgraph.trajectory_io import read_trajectory

KITCHEN_PRISMATIC = ("M2U00394", "M2U00395")
REAL_ROTATION_SIGMA_RAD = float(np.deg2rad(2.0))


def default_real_dir() -> Path:
    return Path(__file__).resolve().parents[4] / "shared" / "data" / "real"


def _groups(root: Path) -> dict[str, list[tuple[Path, JointType]]]:
    groups: dict[str, list[tuple[Path, JointType]]] = {}
    for path in sorted((root / "kitchen-dev").glob("*.log")):
        kind = JointType.PRISMATIC if path.stem in KITCHEN_PRISMATIC else JointType.REVOLUTE
        groups.setdefault(f"kitchen {'drawer' if kind == JointType.PRISMATIC else 'door'} (6-D)", []).append((path, kind))
    for folder in sorted((root / "mechanisms_iros_2010").glob("*")):
        kind = JointType.PRISMATIC if folder.name == "drawer" else JointType.REVOLUTE
        for path in sorted(folder.glob("*.log")):
            groups.setdefault(f"IROS {folder.name} (3-D)", []).append((path, kind))
    return groups


def pseudo_truth(trajectory, kind: JointType):
    """Opening segment, its pseudo-ground-truth motion, its configuration of each sample, noise."""
    pts = trajectory.positions_world
    far = int(np.argmax(np.linalg.norm(pts - pts[0], axis=1)))
    segment = trajectory.subset(np.arange(far + 1))
    if kind == JointType.REVOLUTE:
        fit = fit_circle(segment.positions_world)
        xi = np.r_[fit.normal, -np.cross(fit.normal, fit.centre)]
        configs, residuals = np.asarray(fit.angles), fit.residuals
        if configs[-1] < 0:
            xi, configs = -xi, -configs
    else:
        fit = fit_line(segment.positions_world)
        xi = np.r_[np.zeros(3), fit.direction]
        configs, residuals = (segment.positions_world - segment.positions_world[0]) @ fit.direction, fit.residuals
    import gtsam
    truth = JointTruth(kind, xi, gtsam.Pose3(gtsam.Rot3(), segment.positions_world[0]))
    sigma_p = max(float(np.sqrt(np.mean(np.asarray(residuals) ** 2))), 5e-4)
    return segment, truth, configs, MeasurementNoise(sigma_p, REAL_ROTATION_SIGMA_RAD)


def _window_indices(configs: np.ndarray, kind: JointType, window_deg: float) -> np.ndarray:
    span = np.deg2rad(window_deg) * (1.0 if kind == JointType.REVOLUTE else scoring.REFERENCE_RADIUS_M)
    return np.flatnonzero(configs <= span + 1e-12)


def _evenly_spaced_indices(configs: np.ndarray, n: int) -> np.ndarray:
    targets = np.linspace(configs[0], configs.max(), n)
    return np.unique([int(np.argmin(np.abs(configs - t))) for t in targets])


def real_study(real_dir=None, progress=None, pool=None, methods=scoring.METHODS) -> dict:
    """Window and N studies on every real track, grouped by mechanism; empty if the folder is absent (scored
    on ``pool`` if given)."""
    root = Path(real_dir) if real_dir else default_real_dir()
    if not root.is_dir():
        if real_dir:
            raise InputError(f"real-data folder not found: {root}")
        return {"skipped": f"real-data folder {root} absent"}
    results = {}
    for group, files in _groups(root).items():
        windows = {str(w): [] for w in scoring.WINDOWS_DEG}
        ns = {str(n): [] for n in scoring.N_STUDY}
        info = []
        for path, kind in files:
            trajectory = read_trajectory(path)
            segment, truth, configs, noise = pseudo_truth(trajectory, kind)
            theta_max = float(configs.max())
            info.append({"file": path.name, "range": theta_max, "sigma_position_m": noise.sigma_position_m})
            jobs, where = [], []
            for w in scoring.WINDOWS_DEG:
                idx = _window_indices(configs, kind, w)
                if idx.size >= 3:
                    jobs.append((segment.subset(idx), noise, truth, theta_max))
                    where.append(windows[str(w)])
            for n in scoring.N_STUDY:
                idx = _evenly_spaced_indices(configs, n)
                if idx.size >= 2:
                    jobs.append((segment.subset(idx), noise, truth, theta_max))
                    where.append(ns[str(n)])
            for scores, cell in zip(scoring.score_all(jobs, pool, methods), where):
                cell.append(scores)
            if progress:
                progress(f"real {group} {path.name}")
        results[group] = {
            "files": info,
            "window": {w: (scoring.aggregate_scores(s, files[0][1]) if s else None) for w, s in windows.items()},
            "n": {n: (scoring.aggregate_scores(s, files[0][1]) if s else None) for n, s in ns.items()},
        }
    return results
