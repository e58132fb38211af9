"""The one reader of params.yaml: parsed into typed, validated dataclasses, passed down.

Validation happens before any work starts; a bad value gives one line naming the key, the value
and what is allowed (`ConfigError`).

Profiles: params.yaml is the `default` profile. Every other profile is an overlay in
profiles/<name>.yaml (section → key → value) that replaces some of params.yaml's values; it is
applied by `dvc exp run -S key=value ...` (`elastic-context profile NAME` prints those arguments)
or written out as a whole params file (`elastic-context profile NAME --write FILE`).
"""

from __future__ import annotations

import dataclasses
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from elastic_context.errors import ConfigError

DEFAULT_PARAMS = Path("params.yaml")
PROFILES_DIR = Path("profiles")
DEFAULT_PROFILE = "default"


@dataclass(frozen=True)
class RealConfig:
    """`real:` — loading the knitted-textile recordings (stage load_real)."""

    source_dir: str = "../shared/data/stitch-by-stitch"
    sigma_max: float = 180.0  # N/m (line stress: thickness is unknown)
    n_ec_max: int = 5  # EC vectors for every n in 1..n_ec_max are stored
    n_steps: int = 33  # forecasting displacement steps from 0 to a trial's end
    clamp_mm: float = 35.5  # physical clamp size that sets the camera scale
    outlier_window: int = 15  # frames in the rolling median of the force
    outlier_threshold_n: float = 1.0  # |F − rolling median| above this is a gauge misread
    preload_threshold_n: float = 0.1  # a trial whose first frames exceed this started pre-loaded
    exclude_conditioning: bool = True  # drop video1, the systematically stiffer first stretch
    exclude_preloaded: bool = True  # drop trials whose first frames are missing
    min_frames: int = 50

    def validate(self) -> None:
        _positive("real.sigma_max", self.sigma_max)
        _at_least("real.n_ec_max", self.n_ec_max, 1)
        _at_least("real.n_steps", self.n_steps, 3)
        _positive("real.clamp_mm", self.clamp_mm)
        _at_least("real.outlier_window", self.outlier_window, 3)
        _positive("real.outlier_threshold_n", self.outlier_threshold_n)
        _positive("real.preload_threshold_n", self.preload_threshold_n)
        _at_least("real.min_frames", self.min_frames, 3)
        if not self.source_dir:
            raise ConfigError("real.source_dir: empty; allowed: a directory of *.h5 recordings")


ACCELERATORS = ("cpu", "cuda")  # cuda: eager PyTorch on the GPU (the fused kernels are CPU code)
REAL_MODELS = ("mlp", "ec_curve")  # the paper's MLP; the EC read as curve points with a learned correction (docs/data.md)


@dataclass(frozen=True)
class TrainRealConfig:
    """`train_real:` — the real-world force models over model × n_ec × seed (stage train_real)."""

    models: tuple[str, ...] = REAL_MODELS
    n_ec: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    seeds: tuple[int, ...] = (0, 1, 2, 3, 4, 5)
    hidden: tuple[int, ...] = (8, 8)  # paper: two hidden layers of 8 units
    epochs: int = 1000  # paper
    lr: float = 1e-2
    batch_size: int = 8192  # full batch: the training set has ~5.9k samples
    test_per_stitch: int = 1  # unseen textiles per stitch pattern and split
    accelerator: str = "cpu"

    def validate(self, n_ec_max: int) -> None:
        _one_of("train_real.accelerator", self.accelerator, ACCELERATORS)
        _non_empty("train_real.models", self.models)
        for model in self.models:
            if model not in REAL_MODELS:
                raise ConfigError(f"train_real.models: {model!r} is not allowed; allowed: {', '.join(REAL_MODELS)}")
        _non_empty("train_real.n_ec", self.n_ec)
        for n in self.n_ec:
            if not isinstance(n, int) or not 0 <= n <= n_ec_max:
                raise ConfigError(f"train_real.n_ec: {n!r} is not allowed; allowed: integers 0..{n_ec_max} (real.n_ec_max)")
        _non_empty("train_real.seeds", self.seeds)
        for seed in self.seeds:
            _at_least("train_real.seeds", seed, 0)
        _non_empty("train_real.hidden", self.hidden)
        for width in self.hidden:
            _at_least("train_real.hidden", width, 1)
        _at_least("train_real.epochs", self.epochs, 1)
        _positive("train_real.lr", self.lr)
        _at_least("train_real.batch_size", self.batch_size, 1)
        _at_least("train_real.test_per_stitch", self.test_per_stitch, 1)


@dataclass(frozen=True)
class SimulateConfig:
    """`simulate:` — the PyBullet textiles (stage simulate); k runs over k_start..k_stop by k_step."""

    k_start: int = 20
    k_stop: int = 119  # inclusive
    k_step: int = 14
    workers: int = 2  # processes; PyBullet is single-threaded, so at most one per core
    sigma_max_pa: float = 6000.0
    n_ec: tuple[int, ...] = (1, 2, 5)
    cloth_mass_kg: float = 0.1
    bending: float = 0.1
    damping: float = 1.5
    stretch_dt: float = 1.0 / 240.0
    task_dt: float = 1.0 / 960.0
    stretch_speed: float = 0.1
    task_speed: float = 0.1
    a_max_m: float = 0.12
    n_actions: int = 33

    def k_values(self) -> list[int]:
        return list(range(self.k_start, self.k_stop + 1, self.k_step))

    def validate(self) -> None:
        _positive("simulate.k_start", self.k_start)
        _at_least("simulate.k_step", self.k_step, 1)
        if self.k_stop < self.k_start:
            raise ConfigError(f"simulate.k_stop: {self.k_stop!r} is not allowed; allowed: >= simulate.k_start ({self.k_start}), "
                              "so that the list of elasticities is not empty")
        _at_least("simulate.workers", self.workers, 1)
        _positive("simulate.sigma_max_pa", self.sigma_max_pa)
        _non_empty("simulate.n_ec", self.n_ec)
        for n in self.n_ec:
            _at_least("simulate.n_ec", n, 1)
        for key in ("cloth_mass_kg", "damping", "stretch_dt", "task_dt", "stretch_speed", "task_speed", "a_max_m"):
            _positive(f"simulate.{key}", getattr(self, key))
        _at_least("simulate.n_actions", self.n_actions, 1)


@dataclass(frozen=True)
class TrainSimConfig:
    """`train_sim:` — EC-GNN variants × seeds on the simulated textiles (stage train_sim)."""

    variants: tuple[str, ...] = ("baseline", "oracle", "ec1", "ec2", "ec5")
    seeds: tuple[int, ...] = (0, 1)
    epochs: int = 200
    lr: float = 3e-4  # paper
    batch_size: int = 32  # paper
    hidden: int = 16  # paper
    message_steps: int = 8  # paper: T = 8
    folds: int = 5  # cross-validation over textiles: seed s tests fold s mod folds (5 folds: the paper's 80/20)
    val_textiles: int = 3  # model selection on several textiles, stratified over k
    position_weight: float = 1.0
    force_weight: float = 1.0
    position_noise_m: float = 0.0  # std of the training noise on input positions (GNS, MeshGraphNets)
    selection: str = "rollout"  # rollout: validation rollout force MSE; one_step: one-step validation loss
    val_rollout_every: int = 1  # epochs between validation rollouts (and so between candidate weights)
    threads: int = 2  # fixed, not "all cores": float sums, hence the numbers, depend on the thread count
    accelerator: str = "cpu"

    def validate(self, simulated_n_ec: tuple[int, ...]) -> None:
        _one_of("train_sim.accelerator", self.accelerator, ACCELERATORS)
        _non_empty("train_sim.variants", self.variants)
        for variant in self.variants:
            if variant in ("baseline", "oracle"):
                continue
            digits = variant[2:] if variant.startswith("ec") else ""
            if not digits.isdigit() or int(digits) not in simulated_n_ec:
                raise ConfigError(f"train_sim.variants: {variant!r} is not allowed; allowed: baseline, oracle, "
                                  f"ec<n> for n in simulate.n_ec {list(simulated_n_ec)}")
        _non_empty("train_sim.seeds", self.seeds)
        for seed in self.seeds:
            _at_least("train_sim.seeds", seed, 0)
        for key in ("epochs", "batch_size", "hidden", "message_steps", "threads", "val_textiles", "val_rollout_every"):
            _at_least(f"train_sim.{key}", getattr(self, key), 1)
        _at_least("train_sim.folds", self.folds, 2)
        _positive("train_sim.lr", self.lr)
        if self.position_noise_m < 0:
            raise ConfigError(f"train_sim.position_noise_m: {self.position_noise_m!r} is not allowed; allowed: a number >= 0")
        if self.selection not in ("rollout", "one_step"):
            raise ConfigError(f"train_sim.selection: {self.selection!r} is not allowed; allowed: rollout, one_step")


@dataclass(frozen=True)
class Params:
    real: RealConfig = field(default_factory=RealConfig)
    train_real: TrainRealConfig = field(default_factory=TrainRealConfig)
    simulate: SimulateConfig = field(default_factory=SimulateConfig)
    train_sim: TrainSimConfig = field(default_factory=TrainSimConfig)

    def validate(self) -> "Params":
        self.real.validate()
        self.train_real.validate(self.real.n_ec_max)
        self.simulate.validate()
        self.train_sim.validate(self.simulate.n_ec)
        return self


def _positive(key: str, value: float) -> None:
    if not value > 0:
        raise ConfigError(f"{key}: {value!r} is not allowed; allowed: a number > 0")


def _at_least(key: str, value: int, low: int) -> None:
    if value < low:
        raise ConfigError(f"{key}: {value!r} is not allowed; allowed: an integer >= {low}")


def _one_of(key: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ConfigError(f"{key}: {value!r} is not allowed; allowed: {', '.join(allowed)}")


def _non_empty(key: str, values) -> None:
    if len(values) == 0:
        raise ConfigError(f"{key}: empty list; allowed: at least one value")


def _coerce(key: str, value, annotation):
    """Check `value` against a dataclass field annotation; convert lists to tuples, ints to floats."""
    origin = typing.get_origin(annotation)
    if origin is tuple:
        (item_type, _ellipsis) = typing.get_args(annotation)
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"{key}: {value!r} is not allowed; allowed: a list of {item_type.__name__}")
        return tuple(_coerce(f"{key}[{i}]", item, item_type) for i, item in enumerate(value))
    if origin in (typing.Union, types.UnionType):
        raise TypeError(f"unsupported annotation for {key}")
    if annotation is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: {value!r} is not allowed; allowed: true or false")
        return value
    if annotation is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: {value!r} is not allowed; allowed: an integer")
        return value
    if annotation is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"{key}: {value!r} is not allowed; allowed: a number")
        return float(value)
    if annotation is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: {value!r} is not allowed; allowed: a string")
        return value
    raise TypeError(f"unsupported annotation {annotation!r} for {key}")


def _build(cls, mapping, prefix: str):
    if mapping is None:
        mapping = {}
    if not isinstance(mapping, dict):
        raise ConfigError(f"{prefix}: {mapping!r} is not allowed; allowed: a mapping of settings")
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(mapping) - names)
    if unknown:
        raise ConfigError(f"{prefix}.{unknown[0]}: unknown key; allowed: {', '.join(sorted(names))}")
    values = {}
    for name in names & set(mapping):
        hint = hints[name]
        key = f"{prefix}.{name}"
        if dataclasses.is_dataclass(hint):
            values[name] = _build(hint, mapping[name], key)
        else:
            values[name] = _coerce(key, mapping[name], hint)
    return cls(**values)


def parse_params(raw: dict) -> Params:
    """Params from an already-parsed mapping (used by tests and by load_params)."""
    if not isinstance(raw, dict):
        raise ConfigError(f"params: {type(raw).__name__} is not allowed; allowed: a mapping of sections")
    hints = typing.get_type_hints(Params)
    unknown = sorted(set(raw) - set(hints))
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown section; allowed: {', '.join(sorted(hints))}")
    sections = {name: _build(hints[name], raw.get(name), name) for name in hints}
    return Params(**sections).validate()


def load_params(path: str | Path = DEFAULT_PARAMS) -> Params:
    return parse_params(_read_yaml(Path(path)) or {})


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
