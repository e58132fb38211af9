"""Real knitted-textile recordings (stitch-by-stitch format) → curves, EC and forecasting steps.

File format (one HDF5 file per sample; the file name, less `outputData_` and `.h5`, is the id):
- `/clampSize`, `/fabricSize`: pixels. mm/px = clamp_mm / clampSize; width = fabricSize · mm/px.
- `/videoK/forces` (N,) [N], `/videoK/frames` (N,), `/videoK/traj` (P, 2, N) [px], P = 7 or 4;
  the last two tracked points are always the bottom and the top clamp.

Per trial (documented choices):
- Outliers: a force frame is a gauge misread when it differs from the rolling median of
  `outlier_window` frames by more than `outlier_threshold_n`, or from the rolling median of
  4·`outlier_window` + 1 frames by more than 3·`outlier_threshold_n` (runs of misreads); such
  frames are dropped.
- Single ramp: a trial whose force falls before its peak by more than max(`collapse_min_drop_n`,
  `collapse_fraction` of what it already reached), or whose peak comes before its last
  `max_after_peak_fraction` of frames, is rejected (in the public files relaxation drops at most
  5.8 N and the peak lies in the last 8.4 % of frames). Nor may the force rise between two frames
  by more than `max_force_jump_fraction` of the trial's peak (the public files: at most 20 %): a
  long run of zeroed or missing forces ends in such a jump.
- Tracking glitches: a frame whose clamp-to-clamp length differs from the rolling median of
  `outlier_window` frames by more than `tracking_glitch_mm` is dropped (none in the 16 public
  files; it guards against corrupted or mistracked positions silently bending the curve). A run
  of bad frames longer than that window is its own median, so a trial whose clamp distance then
  still jumps between consecutive frames by more than `max_length_jump_fraction` of l0, or falls
  below `min_length_fraction` of l0, is rejected (the public files move at most 1.8 % of l0 per
  frame). All of these are `real.*` params.
- Length L = clamp-to-clamp distance (Euclidean, mm/px scaled); l0 = L at the first frame;
  strain = (L − l0)/l0; line stress = F / width [N/m].
- Loading curve: the monotone envelope of ec.loading_envelope (isotonic regression up to the peak).
- EC for n = 1..n_ec_max at sigma_max.
- Forecasting steps: n_steps strains equally spaced from 0 to the envelope's last strain, each
  with the force (width × envelope stress) there. The model gets the absolute strain only, never
  a step index or a per-trial step size (either would reveal the trial's end).
- Exclusions (params): video1, the conditioning first stretch; pre-loaded trials (median of the
  first 5 cleaned forces above `preload_threshold_n`: their first frames are missing).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np
from scipy.ndimage import median_filter

from elastic_context import ec
from elastic_context.config import RealConfig
from elastic_context.data.real_records import Textile, Trial
from elastic_context.errors import DataError

FILE_PREFIX = "outputData_"
_VIDEO = re.compile(r"^video(\d+)$")
CONDITIONING_REASON = "conditioning first stretch (real.exclude_conditioning)"
# A file whose only trial is video1 is excluded rather than used: the first stretch is systematically
# stiffer, and mixing it into the data silently would bias every EC read from it. The user decides.
CONDITIONING_HINT = ("; to use video1, pass --keep-conditioning (elastic-context real …) "
                     "or set real.exclude_conditioning: false (params.yaml)")


@dataclass(frozen=True)
class RawTrial:
    name: str
    forces: np.ndarray  # (N,) [N]
    traj: np.ndarray  # (P, 2, N) [px]


@dataclass(frozen=True)
class Recording:
    sample_id: str
    path: Path
    clamp_px: float
    fabric_px: float
    trials: tuple[RawTrial, ...]
    problems: tuple[tuple[str, str], ...] = ()  # (trial, reason) for trials unreadable in the file


@dataclass
class LoadResult:
    textiles: list[Textile] = field(default_factory=list)
    excluded_textiles: list[tuple[str, str]] = field(default_factory=list)  # (sample id, reason)


def sample_id_from_path(path: Path) -> str:
    stem = path.stem
    return stem[len(FILE_PREFIX):] if stem.startswith(FILE_PREFIX) else stem


def parse_sample_id(sample_id: str) -> tuple[str, str, str]:
    """'Acrylic Yarn Garter X' → ('Acrylic Yarn', 'Garter', 'X'); unknown layouts stay readable."""
    parts = sample_id.split()
    if len(parts) >= 3 and parts[-1] in {"X", "Y"}:
        return " ".join(parts[:-2]), parts[-2], parts[-1]
    return sample_id, sample_id, ""


def _scalar(handle: h5py.File, key: str, path: Path) -> float:
    if key not in handle:
        raise DataError(f"{path}: missing dataset /{key}")
    try:
        value = np.asarray(handle[key][()], dtype=float).reshape(-1)
    except (TypeError, ValueError, OSError) as error:
        raise DataError(f"{path}: /{key} is not numeric ({error})") from None
    if value.size != 1 or not np.isfinite(value[0]) or value[0] <= 0:
        raise DataError(f"{path}: /{key} must be one positive finite number, got {value.tolist()[:3]}")
    return float(value[0])


def _read_trial(handle: h5py.File, name: str) -> RawTrial:
    group = handle[name]
    if not isinstance(group, h5py.Group):
        raise DataError(f"/{name} is not a group")
    for key in ("forces", "traj"):
        if key not in group:
            raise DataError(f"missing dataset /{name}/{key}")
    try:
        forces = np.asarray(group["forces"][()], dtype=float)
        traj = np.asarray(group["traj"][()], dtype=float)
    except (TypeError, ValueError, OSError) as error:
        raise DataError(f"/{name}: unreadable data ({error})") from None
    if forces.ndim != 1:
        raise DataError(f"/{name}/forces must be 1-D, got shape {forces.shape}")
    if traj.ndim != 3 or traj.shape[1] != 2 or traj.shape[0] < 2:
        raise DataError(f"/{name}/traj must have shape (P>=2, 2, N), got {traj.shape}")
    if traj.shape[2] != forces.size:
        raise DataError(f"/{name}: traj has {traj.shape[2]} frames, forces has {forces.size}")
    return RawTrial(name=name, forces=forces, traj=traj)


def read_recording(path: str | Path) -> Recording:
    """Read one recording file; file-level problems raise DataError, bad trials are listed."""
    path = Path(path)
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        handle = h5py.File(path, "r")
    except (OSError, ValueError) as error:
        reason = str(error).split(";")[0].split("(")[0].strip() or type(error).__name__
        raise DataError(f"{path}: not a readable HDF5 file ({reason})") from None
    with handle:
        try:
            clamp_px = _scalar(handle, "clampSize", path)
            fabric_px = _scalar(handle, "fabricSize", path)
            names = sorted((k for k in handle.keys() if _VIDEO.match(k)), key=lambda k: int(_VIDEO.match(k).group(1)))
            trials, problems = [], []
            for name in names:
                try:
                    trials.append(_read_trial(handle, name))
                except DataError as error:
                    problems.append((name, str(error)))
        except (OSError, RuntimeError, KeyError) as error:
            raise DataError(f"{path}: corrupt HDF5 content ({type(error).__name__})") from None
    if not names:
        raise DataError(f"{path}: no /videoK groups (trials) found")
    return Recording(sample_id_from_path(path), path, clamp_px, fabric_px, tuple(trials), tuple(problems))


def clean_outliers(forces: np.ndarray, window: int, threshold: float) -> np.ndarray:
    """Boolean mask of frames to keep: |F − rolling median(window)| <= threshold and
    |F − rolling median(4·window + 1)| <= 3·threshold. The wide median catches runs of misreads
    longer than half the short window, which a single median filter takes for the signal."""
    short = median_filter(forces, size=window, mode="nearest")
    wide = median_filter(forces, size=4 * window + 1, mode="nearest")
    return (np.abs(forces - short) <= threshold) & (np.abs(forces - wide) <= 3 * threshold)


def _check_single_ramp(forces: np.ndarray, cfg: RealConfig) -> None:
    """Each trial is one loading ramp. Reject a trial whose force falls, before its peak, by more than
    max(real.collapse_min_drop_n, real.collapse_fraction of what it already reached), or whose peak
    lies before the last real.max_after_peak_fraction of its frames: runs of misreads or missing
    frames that no filter can repair (the public files peak in their last 8.4 % of frames)."""
    peak = int(np.argmax(forces))
    if forces.size - 1 - peak > cfg.max_after_peak_fraction * forces.size:
        raise DataError(f"the force peaks at frame {peak} of {forces.size}, long before the end: "
                        "not a single loading ramp (misread plateau or unloading)")
    rises = np.diff(forces)
    if rises.size and float(rises.max()) > cfg.max_force_jump_fraction * float(forces[peak]):
        frame = int(np.argmax(rises))
        raise DataError(f"force jumps by {rises[frame]:.2f} N ({rises[frame] / forces[peak]:.0%} of its peak) after "
                        f"frame {frame}: misread or missing frames")
    branch = forces[: peak + 1]
    reached = np.maximum.accumulate(branch)
    collapsed = reached - branch > np.maximum(cfg.collapse_min_drop_n, cfg.collapse_fraction * reached)
    if np.any(collapsed):
        frame = int(np.argmax(collapsed))
        raise DataError(f"force collapses from {reached[frame]:.2f} N to {branch[frame]:.2f} N before the peak "
                        f"(frame {frame}): misread or missing frames")


def process_trial(raw: RawTrial, mm_per_px: float, width_m: float, cfg: RealConfig) -> Trial:
    """Curves, EC and forecasting steps of one trial; raises DataError naming the problem."""
    finite = np.isfinite(raw.forces) & np.all(np.isfinite(raw.traj[-2:]), axis=(0, 1))
    if finite.sum() < cfg.min_frames:
        raise DataError(f"only {int(finite.sum())} finite frames (need {cfg.min_frames})")
    forces, clamps = raw.forces[finite], raw.traj[-2:, :, finite]
    keep = clean_outliers(forces, cfg.outlier_window, cfg.outlier_threshold_n)
    n_outliers = int((~keep).sum())
    forces, clamps = forces[keep], clamps[:, :, keep]
    if forces.size < cfg.min_frames:
        raise DataError(f"only {forces.size} frames left after outlier removal (need {cfg.min_frames})")
    _check_single_ramp(forces, cfg)
    with np.errstate(over="ignore", invalid="ignore"):
        length_mm = np.linalg.norm(clamps[1] - clamps[0], axis=0) * mm_per_px
    if not np.all(np.isfinite(length_mm)):
        raise DataError("clamp positions overflow to a non-finite length")
    steady = np.abs(length_mm - median_filter(length_mm, size=cfg.outlier_window, mode="nearest")) <= cfg.tracking_glitch_mm
    forces, length_mm = forces[steady], length_mm[steady]
    if forces.size < cfg.min_frames:
        raise DataError(f"only {forces.size} frames left after removing tracking glitches (need {cfg.min_frames})")
    length_m = length_mm / 1000.0
    l0 = float(length_m[0])
    if l0 <= 0:
        raise DataError("clamps coincide at the first frame (l0 = 0)")
    jumps = np.abs(np.diff(length_m))
    if jumps.size and float(jumps.max()) > cfg.max_length_jump_fraction * l0:
        frame = int(np.argmax(jumps))
        raise DataError(f"clamp distance jumps by {jumps[frame] * 1000:.1f} mm ({jumps[frame] / l0:.0%} of l0) after "
                        f"frame {frame}: mistracked or corrupted positions")
    if float(length_m.min()) < cfg.min_length_fraction * l0:  # a stretch never brings the clamps closer than at rest
        raise DataError(f"clamp distance falls to {length_m.min() * 1000:.1f} mm, below "
                        f"{cfg.min_length_fraction:.0%} of l0 = {l0 * 1000:.1f} mm "
                        "(mistracked or corrupted positions)")
    try:
        strain, stress = ec.stress_strain(forces, length_m - l0, l0, width_m)
        knot_strain, knot_stress = ec.loading_envelope(strain, stress)
        if knot_stress[-1] < cfg.sigma_max:
            raise DataError(
                f"never reaches sigma_max = {cfg.sigma_max:g} N/m (maximum {knot_stress[-1]:.1f} N/m)"
            )
        contexts = {n: ec.elastic_context(strain, stress, n, cfg.sigma_max) for n in range(1, cfg.n_ec_max + 1)}
    except ValueError as error:
        raise DataError(str(error)) from None
    step_strain = np.linspace(0.0, float(knot_strain[-1]), cfg.n_steps)
    step_force = width_m * np.interp(step_strain, knot_strain, knot_stress)
    return Trial(raw.name, l0, n_outliers, knot_strain, knot_stress, contexts, step_strain, step_force)


def is_preloaded(raw: RawTrial, cfg: RealConfig) -> bool:
    head = raw.forces[np.isfinite(raw.forces)][:5]
    return head.size > 0 and float(np.median(head)) > cfg.preload_threshold_n


def build_textile(recording: Recording, cfg: RealConfig) -> Textile:
    mm_per_px = cfg.clamp_mm / recording.clamp_px
    width_m = recording.fabric_px * mm_per_px / 1000.0
    trials, excluded = [], list(recording.problems)
    for index, raw in enumerate(recording.trials):
        if cfg.exclude_conditioning and index == 0 and raw.name == "video1":
            excluded.append((raw.name, CONDITIONING_REASON))
            continue
        if cfg.exclude_preloaded and is_preloaded(raw, cfg):
            excluded.append((raw.name, "starts pre-loaded: first frames missing (real.exclude_preloaded)"))
            continue
        try:
            trials.append(process_trial(raw, mm_per_px, width_m, cfg))
        except DataError as error:
            excluded.append((raw.name, str(error)))
    yarn, stitch, direction = parse_sample_id(recording.sample_id)
    return Textile(recording.sample_id, yarn, stitch, direction, width_m, tuple(trials), tuple(excluded))


def load_directory(source_dir: str | Path, cfg: RealConfig) -> LoadResult:
    """Every *.h5 in `source_dir`; a textile with no usable trial is excluded and listed.

    Raises DataError when the directory is missing or empty, or when nothing usable remains.
    """
    source = Path(source_dir)
    if not source.is_dir():
        raise DataError(f"{source}: no such directory (set real.source_dir)")
    files = sorted(source.glob("*.h5"))
    if not files:
        raise DataError(f"{source}: no *.h5 recordings in this directory")
    result = LoadResult()
    for path in files:
        try:
            textile = build_textile(read_recording(path), cfg)
        except DataError as error:
            result.excluded_textiles.append((sample_id_from_path(path), str(error)))
            continue
        if textile.trials:
            result.textiles.append(textile)
        else:
            reasons = "; ".join(f"{name}: {why}" for name, why in textile.excluded)
            hint = CONDITIONING_HINT if any(why == CONDITIONING_REASON for _name, why in textile.excluded) else ""
            result.excluded_textiles.append((textile.sample_id, f"no usable trial ({reasons}){hint}"))
    if not result.textiles:
        details = "; ".join(f"{sid}: {why}" for sid, why in result.excluded_textiles[:3])
        raise DataError(f"{source}: no usable recording ({details})")
    return result


def coefficient_of_variation(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=float)
    if values.size < 2:
        return float("nan")
    return float(np.std(values, ddof=1) / np.mean(values))


def textile_summary(textile: Textile) -> dict:
    ec1 = np.array([t.ec[1][0] for t in textile.trials])
    return {
        "sample_id": textile.sample_id,
        "yarn": textile.yarn,
        "stitch": textile.stitch,
        "direction": textile.direction,
        "width_m": textile.width_m,
        "trials_kept": [t.name for t in textile.trials],
        "trials_excluded": [{"trial": name, "reason": why} for name, why in textile.excluded],
        "l0_m": {t.name: t.l0_m for t in textile.trials},
        "max_strain": {t.name: t.max_strain for t in textile.trials},
        "outlier_frames": {t.name: t.n_outliers for t in textile.trials},
        "ec_n_per_m": {t.name: {str(n): v.tolist() for n, v in t.ec.items()} for t in textile.trials},
        "ec1_within_sample_cv": None if ec1.size < 2 else coefficient_of_variation(ec1),
    }


def summarize(result: LoadResult) -> dict:
    ec1_means = np.array([np.mean([t.ec[1][0] for t in x.trials]) for x in result.textiles])
    cvs = [c for c in (textile_summary(x)["ec1_within_sample_cv"] for x in result.textiles) if c is not None]
    return {
        "textiles": [textile_summary(x) for x in result.textiles],
        "excluded_textiles": [{"sample_id": sid, "reason": why} for sid, why in result.excluded_textiles],
        "n_textiles": len(result.textiles),
        "n_trials": int(sum(len(x.trials) for x in result.textiles)),
        "ec1_within_sample_cv_median": float(np.median(cvs)) if cvs else None,
        "ec1_between_sample_cv": coefficient_of_variation(ec1_means) if ec1_means.size > 1 else None,
    }


def json_ready(payload):
    """JSON has no NaN: replace non-finite floats by None, recursively."""
    if isinstance(payload, float):
        return payload if np.isfinite(payload) else None
    if isinstance(payload, dict):
        return {k: json_ready(v) for k, v in payload.items()}
    if isinstance(payload, list):
        return [json_ready(v) for v in payload]
    return payload
