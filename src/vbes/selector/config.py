"""Typed configs of the selector and its training, with the presets tiny / small / paper.

* ``tiny``: seconds on one core; for the tests.
* ``small``: the CPU default: a 32 x 32 x 16 memory of 2 cm cells over 0.64 x 0.64 x 0.32 m
  (features at full resolution), 3 input views, 16^3 x 16 crops at the grid's 2 cm (8^3 crops of
  4 cm before: selection and AUC up on three unseen-object sets; BENCHMARKS), the view-consistency loss
  (a second input set per scene: AUC and selection up on held-out objects, BENCHMARKS), and
  half the training scenes mirrored (selection 0.821 -> 0.893 on the validation objects,
  0.817 -> 0.883 on the test objects; BENCHMARKS), and choices among behaviors within 0.01 of
  the top by training success (view invariance 0.856 -> 0.928 on validation objects at the
  same selection; BENCHMARKS); best.pt by validation AUC, which ranks 1,800 labelled pairs
  where selection counts 60 choices (on the test objects of three 36-object seeds: 0.883
  against 0.828 for best.pt by selection, whose pick moved to steps 500-1,500; BENCHMARKS)
  until step 2,500, and from there the mean of the weights at every validation (on 240 scenes
  of 30 unseen objects 0.767 against 0.742 for best.pt by AUC, three seeds; BENCHMARKS);
  6.3-6.7 training samples/s on 2 cores with 16^3 crops, so 6,000 steps of batch 2 with their
  validations take 1,950-2,100 s: the 30-minute limit stops a run near step 4,800-5,500 (validation
  had levelled off by step 5,000; BENCHMARKS) and best.pt is then the mean of the validations
  so far; ``--time-limit 40`` runs all 6,000 steps, and ``vbes reproduce`` lifts the limit.
* ``paper``: the authors' numbers (SPEC section 4): 64^3 memory over 1 m, a 32^3 feature grid,
  5 input views, 16^3 x 64 object crops, 32 depth planes at 64 x 64, Adam 1e-3, batch 2,
  40k iterations; for a GPU.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Literal

from vbes.config import ConfigError, require
from vbes.perception.detector import DetectorConfig
from vbes.perception.encoder2d import Crops2DConfig
from vbes.perception.grnn import GridConfig, GRNNConfig
from vbes.perception.heads import ViewConfig
from vbes.sim.scene import SceneConfig
from vbes.sim.sensors import SensorNoiseConfig

Mode = Literal["joint", "pretrain", "keys"]


def _table_top() -> tuple[float, float, float]:
    return tuple(float(v) for v in SceneConfig().table_top_center)  # type: ignore[return-value]


@dataclass
class ModelConfig:
    """Everything that fixes the network's shapes (a checkpoint is only valid with its own)."""

    grid: GridConfig = field(default_factory=GridConfig)
    grnn: GRNNConfig = field(default_factory=GRNNConfig)
    view: ViewConfig = field(default_factory=ViewConfig)
    detector: DetectorConfig = field(default_factory=DetectorConfig)
    crop_size: float = 0.32
    """Side of the cube cropped around the object's box centre (metres; authors: 0.32)."""
    crop_cells: int = 8
    """Cells per side of the crop (the key is crop_cells^3 x feature_dim long)."""
    logit_scale: float | None = None
    """Divides <F, kappa_i>; default sqrt(crop_cells^3), so initial logits are O(1)."""
    table_top_center: tuple[float, float, float] = field(default_factory=_table_top)
    """World point the grid is placed around (the scene's table-top centre)."""
    features: Literal["grid3d", "crops2d"] = "grid3d"
    """grid3d: the GRNN feature grid (the method); crops2d: a 2D CNN on per-view image crops
    around the projected box centre, pooled over views (Table 1's 2D-feature ablation; no
    occupancy, view or detector heads, so it trains on the labels alone, in mode joint)."""
    crops2d: Crops2DConfig = field(default_factory=Crops2DConfig)
    """The 2D encoder's shapes (used when ``features`` is crops2d)."""

    def validate(self, field_name: str = "model") -> None:
        f = field_name
        require(self.features in ("grid3d", "crops2d"), f"{f}.features", "grid3d or crops2d", self.features)
        self.crops2d.validate(f"{f}.crops2d")
        self.grid.validate(f"{f}.grid")
        self.grnn.validate(f"{f}.grnn")
        self.view.validate(f"{f}.view")
        self.detector.validate(f"{f}.detector")
        require(self.crop_size > 0, f"{f}.crop_size", "a positive size", self.crop_size)
        require(self.crop_cells > 0, f"{f}.crop_cells", "a positive count", self.crop_cells)
        require(
            self.logit_scale is None or self.logit_scale > 0, f"{f}.logit_scale", "a positive scale", self.logit_scale
        )

    @property
    def key_length(self) -> int:
        if self.features == "crops2d":
            return self.crops2d.feature_dim
        return self.crop_cells**3 * self.grnn.feature_dim


@dataclass
class LossConfig:
    """Weights of eq. 4: ``occupancy + view + lambda_afford * afford`` (+ the detector's loss)."""

    lambda_afford: float = 1.0
    occupancy: float = 1.0
    view: float = 1.0
    detector: float = 1.0
    consistency: float = 0.0
    """View consistency (ours, not the paper's): each training scene is also lifted from a
    second, disjoint set of input views, the afford loss is averaged over both, and this
    weights the mean squared difference of the two sets' behavior logits (0: off, one set)."""
    choice: float = 0.0
    """Choice loss (ours): ``-log`` of the softmax mass the logits put on the tried behaviors
    that succeeded, on scenes where one did. The BCE of eq. 2 scores each behavior alone; this
    asks the top one to be a success, and leaves equivalent successes tied (0: off)."""


@dataclass
class TrainConfig:
    """One training run of the selector."""

    preset: str = "small"
    model: ModelConfig = field(default_factory=ModelConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    mode: Mode = "joint"
    """joint: all losses (eq. 4); pretrain: occupancy + view prediction only, no labels needed;
    keys: the 3D network frozen, only the behavior keys learn (the "w/o fine-tuning" ablation)."""
    input_views: int = 3
    """Views lifted into the grid per sample (a further one is the view-prediction target)."""
    target_views: int = 8
    """Views per sample whose point clouds make the occupancy target (all loaded ones at most)."""
    batch_size: int = 2
    """Scenes per training step."""
    lr: float = 1e-3
    lr_schedule: Literal["constant", "cosine"] = "constant"
    """constant: ``lr`` throughout (the authors'); cosine: from ``lr`` down to 0 at ``steps``."""
    ema_decay: float | None = None
    """Validate and keep best.pt on an exponential moving average of the weights with this
    decay per step (e.g. 0.999: about the last 1000 steps); None: the raw weights."""
    swa_from: int | None = None
    """Stochastic weight averaging: from this step on, validation, best.pt and the ``model`` of
    checkpoint.pt are the equal-weight mean of the raw weights at every validation since
    (``torch.optim.swa_utils``), and each validation of the mean replaces best.pt (the product
    is the latest mean, not a pick among them); None: off."""
    crop_jitter: float = 0.0
    """Std (metres) of Gaussian noise added per axis to each training sample's crop centre
    (the detector still learns the true box): keys that tolerate the detector's centre
    errors (median ~1 cm on held-out objects); 0: crops at the true centres (the paper)."""
    sensor_noise: SensorNoiseConfig | None = None
    """Train on the input views as a real RGB-D camera would give them (depth noise, holes,
    colour jitter, calibration error: :mod:`vbes.sim.sensors`), drawn anew per step; the
    occupancy and view targets stay the simulator's. None: the rendered views as they are."""
    mirror: Literal["off", "on", "auto"] = "off"
    """on: mirror each training scene through the vertical x-z plane of the table centre with
    probability 1/2 (views, box, and the labels of each behavior's mirror image; twice the
    objects and poses), refused for a library whose behaviors lack mirror images; auto: on
    where the library has them (grasp-30), off where not (the push libraries)."""
    turn: Literal["off", "on", "auto"] = "off"
    """on: turn each training scene by 0, 1, 2 or 3 quarter turns about the vertical through its
    object, equally likely (the same images from turned poses, the box's extents swapped on odd
    turns, the labels of the behavior that does there what each does on the turned scene, and
    masked where the library has none: a grasp from the robot's side), after any mirroring;
    refused for a library none of whose behaviors has a turned image; auto: on where some do
    (grasp-30), off where none do (the push libraries)."""
    sample: Literal["scenes", "objects"] = "scenes"
    """How training draws its batches: scenes, every training scene equally likely (the paper);
    objects, every training object equally likely, then one of its scenes, so an object
    collected with fewer scenes (another catalogue seed, another machine) weighs as much as
    the others."""
    steps: int = 3000
    """Training steps in all (a resumed run goes on to this many)."""
    time_limit_min: float | None = None
    """Stop (checkpointed, resumable) once training, validations included, has run this many
    minutes; None: no limit."""
    val_every: int = 250
    """Steps between validations on the held-out objects."""
    val_scenes: int | None = None
    """Validate on at most this many held-out scenes (default: all)."""
    val_fraction: float = 0.25
    """Share of the objects held out for validation when the data has no split of its own."""
    choice_margin: float = 0.0
    """The choice among near-equal behaviors (validation, inference): of the behaviors whose
    predicted success is within this of the highest, the one most successful on the training
    data, then the first in the library (:func:`vbes.selector.metrics.choose`); 0: the argmax
    (the paper)."""
    best_metric: Literal["selection", "auc", "loss"] = "selection"
    """Validation figure that picks best.pt (selection success; loss when there are no labels)."""
    checkpoint_every: int = 250
    log_every: int = 10
    seed: int = 0
    """Seed of the initial weights, of each step's batch, of the views drawn per scene, of the
    held-out share of objects where the data has no split of its own, and of the scenes of
    ``sim:`` data."""
    device: str = "cpu"
    """Where the network runs: cpu, cuda, cuda:1, ..."""
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    """Training's forward pass: bf16 autocast (convolutions and matmuls in bfloat16, losses,
    lifts and the optimizer in float32), fp32 throughout, or auto: bf16 on a GPU, fp32 on a CPU
    (this project's CPUs have no bf16 arithmetic: emulated, it is slower). Validation is fp32."""
    prefetch: Literal["auto", "on", "off"] = "auto"
    """Draw and load each step's batch in a background thread while the step before trains:
    auto on a GPU (the CPU is free meanwhile), off on a CPU (the draw would take the cores the
    step uses). The batches are the same either way."""

    def validate(self) -> None:
        self.model.validate()
        require(
            self.model.features == "grid3d" or self.mode == "joint",
            "mode",
            "joint for 2D features (there is no 3D network to pretrain or freeze)",
            self.mode,
        )
        require(self.input_views >= 1, "input_views", "an integer >= 1", self.input_views)
        require(self.target_views >= 1, "target_views", "an integer >= 1", self.target_views)
        require(self.batch_size >= 1, "batch_size", "an integer >= 1", self.batch_size)
        require(self.lr > 0, "lr", "a positive learning rate", self.lr)
        require(self.loss.consistency >= 0, "loss.consistency", "a weight >= 0", self.loss.consistency)
        require(self.loss.choice >= 0, "loss.choice", "a weight >= 0", self.loss.choice)
        require(self.lr_schedule in ("constant", "cosine"), "lr_schedule", "constant or cosine", self.lr_schedule)
        ema = self.ema_decay
        require(ema is None or 0 < ema < 1, "ema_decay", "a decay in (0, 1)", ema)
        swa = self.swa_from
        require(swa is None or swa >= 1, "swa_from", "a step >= 1", swa)
        require(swa is None or ema is None, "swa_from", "None with ema_decay set (one average at a time)", swa)
        require(self.mirror in ("off", "on", "auto"), "mirror", "off, on or auto", self.mirror)
        require(self.turn in ("off", "on", "auto"), "turn", "off, on or auto", self.turn)
        require(self.sample in ("scenes", "objects"), "sample", "scenes or objects", self.sample)
        margin = self.choice_margin
        require(0 <= margin < 1, "choice_margin", "a probability margin in [0, 1)", margin)
        require(self.crop_jitter >= 0, "crop_jitter", "a std >= 0 (metres)", self.crop_jitter)
        if self.sensor_noise is not None:
            self.sensor_noise.validate("sensor_noise")
        require(self.steps >= 1, "steps", "an integer >= 1", self.steps)
        for name in ("val_every", "checkpoint_every", "log_every"):
            require(getattr(self, name) >= 1, name, "an integer >= 1", getattr(self, name))
        require(0 < self.val_fraction < 1, "val_fraction", "a fraction in (0, 1)", self.val_fraction)
        limit = self.time_limit_min
        require(limit is None or limit > 0, "time_limit_min", "a positive number of minutes", limit)
        require(self.precision in ("auto", "fp32", "bf16"), "precision", "auto, fp32 or bf16", self.precision)
        require(self.prefetch in ("auto", "on", "off"), "prefetch", "auto, on or off", self.prefetch)
        self.torch_device()

    def autocast(self) -> bool:
        """Whether training's forward pass runs under bf16 autocast (see ``precision``)."""
        return self.precision == "bf16" or (self.precision == "auto" and self.torch_device().type == "cuda")

    def prefetches(self) -> bool:
        """Whether training draws the next batch in the background (see ``prefetch``)."""
        return self.prefetch == "on" or (self.prefetch == "auto" and self.torch_device().type == "cuda")

    def torch_device(self):
        """The device, refused with a one-line error where this machine lacks it."""
        import torch

        try:
            device = torch.device(self.device)
        except RuntimeError:
            raise ConfigError(f"device: expected cpu or cuda[:N], got {self.device!r}") from None
        if device.type == "cuda" and not torch.cuda.is_available():
            raise ConfigError(f"device: {self.device!r} is not available on this machine (use --device cpu)")
        return device

    @property
    def use_labels(self) -> bool:
        return self.mode != "pretrain"

    @property
    def view_consistency(self) -> bool:
        """Whether training steps draw a second input set (the consistency loss is on)."""
        return self.loss.consistency > 0 and self.mode != "pretrain"

    @property
    def views_per_scene(self) -> int:
        """Views to load per scene: the occupancy-target views, and at least the inputs twice
        (validation's second draw for view invariance) plus the view-prediction target (and
        the second input set of the consistency loss)."""
        second = 2 * self.input_views + 1 if self.view_consistency else 0
        return max(self.target_views, 2 * self.input_views, self.input_views + 1, second)


def _model(
    grid: GridConfig,
    channels: tuple[int, int, int],
    feature_dim: int,
    view: tuple[int, int],
    crop_cells: int,
    up_levels: Literal[2, 3] = 3,
    fusion: Literal["features", "input"] = "input",
    crops2d: Crops2DConfig | None = None,
) -> ModelConfig:
    """A model whose head widths follow the feature width; ``view`` = (image side, depth planes);
    ``crops2d`` is the 2D ablation's encoder at this scale (sized to about the 3D network's
    parameter count where that is practical, as the paper did: in ``small`` 0.63M against the
    8^3-crop selector's 0.68M for 30 behaviors; the 16^3 x 16 keys of the 16^3 crops alone
    hold 1.97M of its 2.40M)."""
    return ModelConfig(
        crops2d=crops2d or Crops2DConfig(),
        grid=grid,
        grnn=GRNNConfig(channels=channels, feature_dim=feature_dim, up_levels=up_levels, fusion=fusion),
        view=ViewConfig(size=(view[0], view[0]), planes=view[1], hidden=2 * feature_dim),
        detector=DetectorConfig(hidden=feature_dim),
        crop_cells=crop_cells,
    )


def tiny() -> TrainConfig:
    crops2d = Crops2DConfig(image=16, channels=(8, 16), feature_dim=64)
    model = _model(GridConfig(shape=(8, 16, 16)), (8, 16, 16), 8, (16, 8), crop_cells=4, crops2d=crops2d)
    return TrainConfig("tiny", model, input_views=2, target_views=4, steps=20, val_every=10, checkpoint_every=10)


def small() -> TrainConfig:
    crops2d = Crops2DConfig(image=32, channels=(32, 64, 128), feature_dim=256)
    model = _model(GridConfig(shape=(16, 32, 32)), (16, 32, 64), 16, (32, 16), crop_cells=16, crops2d=crops2d)
    return TrainConfig(
        "small",
        model,
        LossConfig(consistency=1.0),
        input_views=3,
        mirror="auto",
        choice_margin=0.01,
        best_metric="auc",
        swa_from=2500,
        target_views=8,
        steps=6000,
        time_limit_min=30.0,
        val_every=500,
        val_scenes=120,
    )


def paper() -> TrainConfig:
    grid = GridConfig(extent=(1.0, 1.0, 1.0), offset=(0.0, 0.0, 0.0), shape=(64, 64, 64))
    crops2d = Crops2DConfig(image=64, channels=(32, 64, 128, 256), feature_dim=1024)
    model = _model(grid, (32, 64, 128), 64, (64, 32), crop_cells=16, up_levels=2, fusion="features", crops2d=crops2d)
    steps = {"steps": 40_000, "val_every": 2000, "checkpoint_every": 1000}
    return TrainConfig("paper", model, input_views=5, target_views=30, device="cuda", **steps)


PRESETS: dict[str, Callable[[], TrainConfig]] = {"tiny": tiny, "small": small, "paper": paper}


def preset(name: str) -> TrainConfig:
    """The preset of that name (a fresh copy)."""
    if name not in PRESETS:
        raise ConfigError(f"preset: expected one of {list(PRESETS)}, got {name!r}")
    return PRESETS[name]()
