"""The one reader of params.yaml: parsed into typed, validated pydantic models, passed down.

Every key of params.yaml is a field of one model below (`extra="forbid"`: an unknown key is an
error), with its type and its allowed range; the models' defaults are the one set of defaults, the
default profile's values (params.yaml states every key, so that DVC tracks it, with the same
values: tests/test_config.py checks both ways). Validation happens before any work starts; a bad
value gives one line naming the key, the value and what is allowed (`ConfigError`).

Profiles: params.yaml is the `default` profile. Every other profile is an overlay in
profiles/<name>.yaml (section → key → value) that replaces some of params.yaml's values; it is
applied by `dvc exp run -S key=value ...` (`elastic-context profile NAME` prints those arguments)
or written out as a whole params file (`elastic-context profile NAME --write FILE`).
"""

from __future__ import annotations

import re
import typing
from pathlib import Path
from typing import Annotated, Literal

import yaml
from pydantic import BaseModel, ConfigDict, Field, Strict, ValidationError, field_validator

from elastic_context.errors import ConfigError

DEFAULT_PARAMS = Path("params.yaml")
PROFILES_DIR = Path("profiles")
DEFAULT_PROFILE = "default"

# cuda: eager PyTorch on the GPU (the fused kernels are CPU code)
Accelerator = Literal["cpu", "cuda"]
# the paper's MLP; the EC read as curve points with a learned correction (docs/data.md)
RealModel = Literal["mlp", "ec_curve"]
REAL_MODELS = typing.get_args(RealModel)
# stitch: one textile per stitch pattern held out (seeded); stretch: the stretchiest held out (data/real_samples.py)
RealSplit = Literal["stitch", "stretch"]
REAL_SPLITS = typing.get_args(RealSplit)
FIXED_VARIANTS = ("baseline", "oracle")
_EC_VARIANT = re.compile(r"^ec(\d+)$")

# Strict scalars: YAML's 5 is no float's "5", true no integer; an integer is a fine number.
Int = Annotated[int, Strict()]
Count = Annotated[int, Strict(), Field(ge=1)]
Seed = Annotated[int, Strict(), Field(ge=0)]
Positive = Annotated[float, Strict(), Field(gt=0.0)]
NonNegative = Annotated[float, Strict(), Field(ge=0.0)]
Flag = Annotated[bool, Strict()]
Text = Annotated[str, Strict(), Field(min_length=1)]
Rate = Annotated[float, Strict(), Field(gt=0.0, lt=1.0)]
Percentile = Annotated[float, Strict(), Field(gt=0.0, lt=100.0)]


def _non_empty_list(default: tuple):
    return Field(default=default, min_length=1)


def variant_n_ec(variant: str) -> int | None:
    """n_ec of an `ec<n>` variant; None for baseline/oracle; ConfigError for an unknown name."""
    if variant in FIXED_VARIANTS:
        return None
    match = _EC_VARIANT.match(variant)
    if not match or int(match.group(1)) < 1:
        raise ConfigError(f"variant {variant!r} is not allowed; allowed: baseline, oracle, ec<n> with n >= 1")
    return int(match.group(1))


class Section(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class RealConfig(Section):
    """`real:` — loading the knitted-textile recordings (stage load_real)."""

    source_dir: Text = "data/raw/stitch-by-stitch"
    sigma_max: Positive = 180.0  # N/m (line stress: thickness is unknown)
    n_ec_max: Count = 5  # EC vectors for every n in 1..n_ec_max are stored
    n_steps: Annotated[int, Strict(), Field(ge=3)] = 33  # forecasting displacement steps from 0 to a trial's end
    clamp_mm: Positive = 35.5  # physical clamp size that sets the camera scale
    outlier_window: Annotated[int, Strict(), Field(ge=3)] = 15  # frames in the rolling median of the force
    outlier_threshold_n: Positive = 1.0  # |F − rolling median| above this is a gauge misread
    preload_threshold_n: Positive = 0.1  # a trial whose first frames exceed this started pre-loaded
    exclude_conditioning: Flag = True  # drop video1, the systematically stiffer first stretch
    exclude_preloaded: Flag = True  # drop trials whose first frames are missing
    min_frames: Annotated[int, Strict(), Field(ge=3)] = 50
    # corruption guards (data/real.py; none fires on the 16 public files: docs/reliability.md)
    tracking_glitch_mm: Positive = 2.0  # a clamp length this far from its rolling median is a tracking glitch
    max_length_jump_fraction: Positive = 0.1  # of l0, between consecutive kept frames (public files: ≤ 1.8 %)
    min_length_fraction: Positive = 0.9  # of l0: a stretch never brings the clamps closer than this
    max_force_jump_fraction: Positive = 0.4  # of the trial's peak force, between consecutive frames (public: ≤ 20 %)
    collapse_fraction: Positive = 0.5  # a fall before the peak by more than this share of what was reached …
    collapse_min_drop_n: Positive = 8.0  # … and more than this [N] rejects the trial (public holds: ≤ 5.8 N)
    max_after_peak_fraction: Positive = 0.25  # of the frames: a peak earlier than this before the end rejects it


class TrainRealConfig(Section):
    """`train_real:` — the real-world force models over model × n_ec × seed (stage train_real)."""

    models: tuple[RealModel, ...] = _non_empty_list(REAL_MODELS)
    n_ec: tuple[Int, ...] = _non_empty_list((0, 1, 2, 3, 4, 5))  # each within 0..real.n_ec_max (checked with it)
    seeds: tuple[Seed, ...] = _non_empty_list((0, 1, 2, 3))  # stitch split: one repetition of the 4 folds; the paper profile runs two
    stretch_seeds: tuple[Seed, ...] = _non_empty_list((0, 1))  # the stretch split's: initial weights only (its test textiles are fixed); a subset of seeds
    hidden: tuple[Count, ...] = _non_empty_list((8, 8))  # paper: two hidden layers of 8 units
    epochs: Count = 1000  # paper
    lr: Positive = 1e-2
    batch_size: Count = 8192  # full batch: the training set has ~5.9k samples
    stitch_folds: Annotated[int, Strict(), Field(ge=2)] = 4  # the stitch split's stratified K-fold cross-validation over textiles
    splits: tuple[RealSplit, ...] = _non_empty_list(REAL_SPLITS)
    stretch_test_textiles: Count = 4  # the stretch split holds out this many of the stretchiest textiles
    ec_curve_tail: Literal["tangent", "curvature"] = "curvature"  # ec_curve's base past the last EC point
    ec_curve_beyond: Literal["free", "hold", "fade", "base", "plateau"] = "base"  # its correction past the training range
    ec_curve_fade_width: Positive = 0.1  # in u, for ec_curve_beyond: fade
    # calibration pulls for force-limited pulling (docs/pulling.md): an inner cross-validation over
    # the training textiles of each run of these splits and n_EC values
    calibration_folds: Annotated[int, Strict(), Field(ge=2)] = 3
    calibration_contexts: Literal["first", "every"] = "every"  # a held-out textile's pulls: first trial as context, or every ordered pair
    calibrated_splits: tuple[RealSplit, ...] = ("stitch",)
    calibrated_n_ec: tuple[Seed, ...] = (1, 5)
    threads: Count = 1  # torch threads per run: for an 8-unit MLP thread start-up costs more than it saves
    workers: Count = 2  # local processes that train the stale runs together; no result depends on it
    accelerator: Accelerator = "cpu"

    def seeds_of(self, split: str) -> tuple[int, ...]:
        """The seeds a split family runs: the stretch split's fixed test textiles need only a few
        initialisations; every other split's seeds are folds."""
        return self.stretch_seeds if split == "stretch" else self.seeds

    def inner_folds(self, split: str, n_ec: int) -> int:
        """The inner folds that calibrate the run (split, n_ec); 0: the run is not calibrated."""
        return self.calibration_folds if split in self.calibrated_splits and n_ec in self.calibrated_n_ec else 0


class SimulateConfig(Section):
    """`simulate:` — the PyBullet textiles (stage simulate); k runs over k_start..k_stop by k_step."""

    k_start: Annotated[int, Strict(), Field(gt=0)] = 20
    k_stop: Int = 119  # inclusive; >= k_start (checked with it)
    k_step: Count = 5
    workers: Count = 2  # processes; PyBullet is single-threaded, so at most one per core
    sigma_max_pa: Positive = 6000.0
    n_ec: tuple[Count, ...] = _non_empty_list((1, 2, 5))
    cloth_mass_kg: Positive = 0.1
    bending: NonNegative = 0.1
    damping: Positive = 1.5
    stretch_dt: Positive = 1.0 / 240.0
    task_dt: Positive = 1.0 / 960.0
    task_stable_k: Positive = 119.0  # the stiffest k task_dt holds; a stiffer textile's task step gets ceil(k / it) physics substeps
    # textiles that stiffen (sim/mesh.py's crimp): 0 and no damping_min give today's flat cloth at the scene's damping
    crimp_max: NonNegative = 0.0  # textile i's crimp: crimp_max × the i-th Halton point (base 2)
    damping_min: Positive | None = None  # its spring damping: log-uniform from damping down to this (Halton base 3)
    stretch_speed: Positive = 0.1
    task_speed: Positive = 0.3
    a_max_m: Positive = 0.12
    n_actions: Count = 33
    # the scene (sim/records.py SceneConfig; docs/data.md says why each value)
    n_vertices: Annotated[int, Strict(), Field(ge=3)] = 25  # cloth mesh: n × n vertices
    side_m: Positive = 0.18  # cloth side l0
    friction: NonNegative = 0.5
    collision_margin_m: Positive = 0.003
    face_contact: Annotated[int, Strict(), Field(ge=0, le=1)] = 1  # PyBullet's useFaceContact
    gripper_mass_kg: Positive = 0.2
    kp: Positive = 400.0  # N/m, the grippers' PD gain (critically damped)
    grasp_count: Count = 5  # vertices of each grasped edge held by a gripper
    sphere_radius_m: Positive = 0.05
    cloth_height_m: Positive = 0.08  # cloth plane above the sphere centre
    max_node_speed: Positive = 20.0  # m/s: the stability guard
    max_force: Positive = 200.0  # N: the stability guard
    max_penetration_m: Positive = 0.01  # into the sphere: the stability guard
    # the episode (sim/records.py EpisodeConfig)
    area_m2: Positive = 0.18e-3  # cross-section A0 (paper)
    stretch_settle_s: Positive = 0.5  # the hanging cloth must be at rest before the tare
    task_settle_s: Positive = 0.25
    max_stretch_strain: Positive = 1.5  # a stretch that has not reached sigma_max_pa by then fails
    n_coarse: Annotated[int, Strict(), Field(ge=2)] = 12  # graph resolution: n × n nodes
    contact_rise_n: Positive = 0.05  # force rise over its running minimum that marks first contact
    max_approach_m: Positive = 0.15  # descent without contact that fails the textile
    smooth_window: Annotated[int, Strict(), Field(ge=3)] = 21  # Savitzky–Golay window of the forces (paper)
    smooth_polyorder: Count = 3

    def k_values(self) -> list[int]:
        return list(range(self.k_start, self.k_stop + 1, self.k_step))


class TrainSimConfig(Section):
    """`train_sim:` — EC-GNN variants × seeds on the simulated textiles (stage train_sim)."""

    variants: tuple[Text, ...] = _non_empty_list(("baseline", "oracle", "ec1"))  # baseline, oracle, ec<n> for n in simulate.n_ec
    seeds: tuple[Seed, ...] = _non_empty_list((0, 1, 2, 3, 4))
    epochs: Count = 40
    lr: Positive = 3e-4  # paper
    batch_size: Count = 32  # paper
    hidden: Count = 16  # paper
    message_steps: Count = 8  # paper: T = 8
    folds: Annotated[int, Strict(), Field(ge=2)] = 5  # cross-validation over textiles: seed s tests fold s mod folds
    val_textiles: Count = 3  # model selection on several textiles, stratified over k
    position_weight: NonNegative = 1.0
    force_weight: NonNegative = 1.0
    position_noise_m: NonNegative = 0.0  # std of the training noise on input positions (GNS, MeshGraphNets)
    selection: Literal["rollout", "one_step"] = "rollout"  # validation rollout force MSE, or one-step validation loss
    val_rollout_every: Count = 5  # epochs between validation rollouts (and so between candidate weights)
    threads: Count = 2  # fixed, not "all cores": float sums, hence the numbers, depend on the thread count
    workers: Count = 1  # local processes that train the stale runs together (each uses `threads` cores)
    accelerator: Accelerator = "cpu"


class PullConfig(Section):
    """`pull:` — force-limited pulling planned on the forecasts (stage pull, docs/pulling.md)."""

    alphas: tuple[Rate, ...] = _non_empty_list((0.05, 0.10))  # target violation rates of the calibrated margin
    limit_percentiles: tuple[Percentile, ...] = _non_empty_list((25.0, 50.0, 75.0))  # of the training textiles' force
    sim_limits_n: tuple[Positive, ...] = (2.0, 4.0)  # fixed limits [N] for the simulated textiles
    real_n_ec_shown: tuple[Seed, ...] = _non_empty_list((1, 5))  # n_EC values of the real-textile table
    target_violation_rate: Rate = 0.05  # the bar the report's sentences hold the calibrated plans to ...
    target_efficiency: Rate = 0.9       # ... at this median efficiency a*/a_opt
    real_target_violation_rate: Rate = 0.05  # the real plans' bar (a rate is tested against it: stats/verdicts.py) ...
    real_target_efficiency: Rate = 0.85      # ... at this median efficiency


class VerdictsConfig(Section):
    """`verdicts:` — how every conclusion is tested (elastic_context/stats/verdicts.py, docs/statistics.md)."""

    alpha: Rate = 0.05  # level of every test (two-sided for differences), Holm-corrected over a comparison's n_EC values
    margin_ratio: Annotated[float, Strict(), Field(gt=1.0)] = 1.25  # "equivalent" / "no worse": an error ratio within this factor


class ReportConfig(Section):
    """`report:` — what the reports say of the run itself."""

    profile: Text = DEFAULT_PROFILE  # the profile's name, in the results' provenance line (each profile sets its own)


class Params(Section):
    real: RealConfig = Field(default_factory=RealConfig)
    train_real: TrainRealConfig = Field(default_factory=TrainRealConfig)
    simulate: SimulateConfig = Field(default_factory=SimulateConfig)
    train_sim: TrainSimConfig = Field(default_factory=TrainSimConfig)
    pull: PullConfig = Field(default_factory=PullConfig)
    verdicts: VerdictsConfig = Field(default_factory=VerdictsConfig)
    report: ReportConfig = Field(default_factory=ReportConfig)

    @field_validator("real", "train_real", "simulate", "train_sim", "pull", "verdicts", mode="before")
    @classmethod
    def _empty_section(cls, value):
        return {} if value is None else value  # `real:` with nothing under it


def _allowed(error: dict) -> str:
    """What a pydantic error says is allowed, in the words of the params file."""
    kind, context = error["type"], error.get("ctx", {})
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return "an integer"
    if kind in ("float_type", "float_parsing"):
        return "a number"
    if kind == "bool_type":
        return "true or false"
    if kind == "string_type":
        return "a string"
    if kind in ("tuple_type", "list_type"):
        return "a list"
    if kind in ("model_type", "dict_type", "model_attributes_type"):
        return "a mapping of settings"
    if kind in ("greater_than", "greater_than_equal"):
        bound = context.get("gt", context.get("ge"))
        sign = ">" if kind == "greater_than" else ">="
        return f"a number {sign} {bound:g}" if isinstance(bound, float) else f"an integer {sign} {bound}"
    if kind == "string_too_short":
        return "a non-empty string"
    if kind == "literal_error":
        return context["expected"].replace("'", "").replace(" or ", ", ")
    if kind == "value_error":  # a validator's own words
        return str(context.get("error", error["msg"]))
    return error["msg"]


def _key(location: tuple) -> str:
    """`section.key`; the offending value names the list item, as a user reads it."""
    return ".".join(str(part) for part in location if not isinstance(part, int))


def _config_error(error: dict) -> ConfigError:
    key, value, kind = _key(error["loc"]), error["input"], error["type"]
    if kind == "extra_forbidden":
        model = Params if len(error["loc"]) == 1 else Params.model_fields[error["loc"][0]].annotation
        what = "section" if len(error["loc"]) == 1 else "key"
        return ConfigError(f"{key}: unknown {what}; allowed: {', '.join(sorted(model.model_fields))}")
    if kind == "too_short":
        return ConfigError(f"{key}: empty list; allowed: at least one value")
    if isinstance(error.get("ctx", {}).get("gt", error.get("ctx", {}).get("ge")), float) and type(value) is int:
        value = float(value)  # the value as the number it stands for
    return ConfigError(f"{key}: {value!r} is not allowed; allowed: {_allowed(error)}")


def _check_across_keys(params: Params) -> Params:
    """The constraints that involve two keys."""
    sim, n_ec_max = params.simulate, params.real.n_ec_max
    if sim.k_stop < sim.k_start:
        raise ConfigError(f"simulate.k_stop: {sim.k_stop!r} is not allowed; allowed: >= simulate.k_start ({sim.k_start}), "
                          "so that the list of elasticities is not empty")
    if sim.damping_min is not None and sim.damping_min > sim.damping:
        raise ConfigError(f"simulate.damping_min: {sim.damping_min!r} is not allowed; allowed: at most simulate.damping "
                          f"({sim.damping}), the top of the textiles' damping range")
    for key in ("n_ec", "calibrated_n_ec"):
        for n in getattr(params.train_real, key):
            if not 0 <= n <= n_ec_max:
                raise ConfigError(f"train_real.{key}: {n!r} is not allowed; allowed: integers 0..{n_ec_max} "
                                  "(real.n_ec_max)")
    extra = sorted(set(params.train_real.stretch_seeds) - set(params.train_real.seeds))
    if extra:
        raise ConfigError(f"train_real.stretch_seeds: {extra} is not allowed; allowed: a subset of train_real.seeds "
                          f"{list(params.train_real.seeds)}")
    for variant in params.train_sim.variants:
        try:
            n = variant_n_ec(variant)
        except ConfigError:
            raise ConfigError(f"train_sim.variants: {variant!r} is not allowed; allowed: baseline, oracle, "
                              f"ec<n> for n in simulate.n_ec {list(sim.n_ec)}") from None
        if n is not None and n not in sim.n_ec:
            raise ConfigError(f"train_sim.variants: {variant!r} is not allowed; allowed: baseline, oracle, "
                              f"ec<n> for n in simulate.n_ec {list(sim.n_ec)}")
    return params


def parse_params(raw: dict) -> Params:
    """Params from an already-parsed mapping (used by tests and by load_params)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"params: {type(raw).__name__} is not allowed; allowed: a mapping of sections")
    try:
        params = Params.model_validate(raw)
    except ValidationError as error:
        raise _config_error(error.errors()[0]) from None
    return _check_across_keys(params)


def load_params(path: str | Path = DEFAULT_PARAMS) -> Params:
    return parse_params(load_raw_params(path))


def load_raw_params(path: str | Path = DEFAULT_PARAMS) -> dict:
    """The params file as parsed YAML, before validation (ConfigError where it is missing or not YAML)."""
    return _read_yaml(Path(path)) or {}


def _read_yaml(path: Path):
    if not path.is_file():
        raise ConfigError(f"{path}: no such params file")
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as error:
        raise ConfigError(f"{path}: not valid YAML ({str(error).splitlines()[0]})") from None


def profile_names(profiles_dir: str | Path = PROFILES_DIR) -> list[str]:
    return [DEFAULT_PROFILE] + sorted(p.stem for p in Path(profiles_dir).glob("*.yaml"))


def profile_overrides(name: str, profiles_dir: str | Path = PROFILES_DIR) -> dict[str, object]:
    """{"section.key": value} of a profile's overlay; {} for the default profile."""
    if name == DEFAULT_PROFILE:
        return {}
    path = Path(profiles_dir) / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"profile: {name!r} does not exist; allowed: {', '.join(profile_names(profiles_dir))}")
    overlay = _read_yaml(path) or {}
    if not isinstance(overlay, dict):
        raise ConfigError(f"{path}: not allowed; allowed: a mapping of sections")
    overrides = {}
    for section, values in overlay.items():
        if not isinstance(values, dict):
            raise ConfigError(f"{path}: {section}: {values!r} is not allowed; allowed: a mapping of settings")
        overrides.update({f"{section}.{key}": value for key, value in values.items()})
    return overrides


def apply_overrides(raw: dict, overrides: dict[str, object]) -> dict:
    """A copy of a parsed params mapping with "section.key" values replaced."""
    merged = {section: dict(values or {}) for section, values in (raw or {}).items()}
    for dotted, value in overrides.items():
        section, key = dotted.split(".", 1)
        merged.setdefault(section, {})[key] = value
    return merged


def profile_params(name: str, params_path: str | Path = DEFAULT_PARAMS,
                   profiles_dir: str | Path = PROFILES_DIR) -> tuple[dict, Params]:
    """(merged raw mapping, validated Params) of params.yaml with a profile applied."""
    merged = apply_overrides(_read_yaml(Path(params_path)) or {}, profile_overrides(name, profiles_dir))
    return merged, parse_params(merged)
