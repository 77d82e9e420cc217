"""The Table-1 grid: hidden layouts, training profiles, and vectorised training of the repeats.

All repeats of one layout train at once as a :class:`~tensegrity_rs.predictor.StackedMLP`
(weights with a leading repeat axis, batched matmuls). The repeats do not interact: the loss
is the sum of per-repeat means, the optimisers (RMSprop, Adam) are elementwise, and every
repeat draws its own initial weights and batch order from its own seed, so the stacked run
gives the same numbers as training the repeats one after another (``vectorise=False``).

Example:
    >>> get_layout("[80 80 60 50]")
    ('80-80-60-50', (80, 80, 60, 50))
    >>> get_profile("paper").epochs, get_profile("paper").repeats
    (1500, 20)
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch
from numpy.typing import NDArray
from tqdm.auto import tqdm

from tensegrity_rs import _core
from tensegrity_rs._summary import Summary, span
from tensegrity_rs.predictor import (
    OutputCodec,
    Predictor,
    StackedMLP,
    decode,
    encode,
)
from tensegrity_rs.structure import Structure
from tensegrity_rs.verification import fk_accuracy

# The 16 hidden layouts of the paper's Table 1, by name.
LAYOUTS: dict[str, tuple[int, ...]] = {
    "-".join(map(str, hidden)): hidden
    for hidden in [
        (10,),
        (20,),
        (30,),
        (40,),
        (80,),
        (10, 10),
        (20, 20),
        (30, 30),
        (40, 40),
        (80, 80),
        (10, 10, 10),
        (20, 20, 20),
        (80, 40, 40),
        (80, 80, 60, 50),
        (80, 80, 80, 80),
        (80, 80, 80, 80, 80),
    ]
}
SHUFFLE_SEED_OFFSET = 1_000_003


def get_layout(layout: str | tuple[int, ...] | list[int]) -> tuple[str, tuple[int, ...]]:
    """Name and hidden sizes of a Table-1 layout: ``"80-80-60-50"``, ``"[80 80 60 50]"`` or
    ``(80, 80, 60, 50)``. Anything else raises TensegrityInputError listing the layouts.

    Example:
        >>> get_layout((10, 10))
        ('10-10', (10, 10))
    """
    if isinstance(layout, str):
        parts = layout.strip().strip("[]()").replace(",", " ").replace("-", " ").split()
    else:
        parts = list(layout)
    try:
        hidden = tuple(int(p) for p in parts)
    except ValueError:
        hidden = ()
    name = "-".join(map(str, hidden))
    if name not in LAYOUTS:
        raise _core.TensegrityInputError(
            f"layout: unknown {layout!r}; the Table-1 layouts are {', '.join(LAYOUTS)}"
        )
    return name, hidden


@dataclass(frozen=True)
class Profile:
    """Training settings. Dataset choices (pool, label clearance) are not part of it.

    ``validation_ratio`` is validation : training (0.2 is the paper's 1 : 5);
    ``test_fraction`` of the openings is held out first and, when positive, is the split the
    results are reported on (otherwise the validation split, as in the paper). ``classes``
    0 means one class per distinct training label configuration; a positive number
    clusters the labels into that many classes (k-means), and ``refine`` adds a regression
    head for the residual from the class centre. ``target="fit_set"`` trains the classifier
    on every class that fits the opening with a ``fit_margin`` clearance (plus the label):
    the loss is ``-log`` of the probability mass on that set. ``eval_every`` is how often
    (epochs) the FK-verified validation accuracy is measured (0: never during training);
    ``early_stopping="accuracy"`` keeps, per repeat, the weights with the best validation
    accuracy and stops once no repeat improved for ``patience`` epochs.
    """

    name: str
    optimizer: Literal["rmsprop", "adam"] = "rmsprop"
    learning_rate: float = 1e-3
    batch_size: int = 512
    epochs: int = 1500
    repeats: int = 20
    validation_ratio: float = 0.2
    test_fraction: float = 0.0
    encoding: Literal["raw", "sign_invariant"] = "raw"
    head: Literal["regression", "classification"] = "regression"
    classes: int = 0
    refine: bool = False
    target: Literal["label", "fit_set"] = "label"
    fit_margin: float = 0.03
    early_stopping: Literal["none", "accuracy"] = "none"
    patience: int = 0
    eval_every: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        checks = [
            (self.optimizer in ("rmsprop", "adam"), "optimizer", "rmsprop or adam"),
            (self.learning_rate > 0, "learning_rate", "positive"),
            (self.batch_size >= 1, "batch_size", "at least 1"),
            (self.epochs >= 1, "epochs", "at least 1"),
            (self.repeats >= 1, "repeats", "at least 1"),
            (0 < self.validation_ratio <= 1, "validation_ratio", "in (0, 1]"),
            (0 <= self.test_fraction < 1, "test_fraction", "in [0, 1)"),
            (self.encoding in ("raw", "sign_invariant"), "encoding", "raw or sign_invariant"),
            (self.head in ("regression", "classification"), "head", "regression/classification"),
            (self.classes >= 0, "classes", "0 or more"),
            (not self.refine or self.head == "classification", "refine", "classification only"),
            (
                self.target == "label"
                or (self.head == "classification" and self.classes == 0 and not self.refine),
                "target",
                "label, or fit_set with one class per label configuration",
            ),
            (0 <= self.fit_margin < 1, "fit_margin", "in [0, 1)"),
            (self.early_stopping in ("none", "accuracy"), "early_stopping", "none or accuracy"),
            (
                self.early_stopping == "none" or self.eval_every >= 1,
                "eval_every",
                "at least 1 with early stopping",
            ),
            (self.patience >= 0 and self.eval_every >= 0, "patience", "non-negative"),
        ]
        for ok, arg, want in checks:
            if not ok:
                raise _core.TensegrityInputError(
                    f"{arg}: must be {want}, got {getattr(self, arg)!r}"
                )


PROFILES: dict[str, Profile] = {
    # The paper (section 5): RMSprop 1e-3, batch 512, 1500 epochs, 20 seeds, val:train 1:5,
    # raw normal, regression on the labels, MSE, reported on the validation split.
    "paper": Profile("paper"),
    # Ours: sign-invariant input, one class per label configuration (cross-entropy), the
    # FK-verified validation accuracy picks the epoch; reported on a held-out test split.
    "default": Profile(
        "default",
        epochs=300,
        repeats=5,
        test_fraction=0.1,
        encoding="sign_invariant",
        head="classification",
        early_stopping="accuracy",
        patience=60,
        eval_every=1,
    ),
    # A few epochs and repeats of the default protocol: `make demo` and the tests.
    "quick": Profile(
        "quick",
        epochs=20,
        repeats=2,
        test_fraction=0.1,
        encoding="sign_invariant",
        head="classification",
        early_stopping="accuracy",
        patience=10,
        eval_every=1,
    ),
}


def get_profile(name: str | Profile, **overrides: Any) -> Profile:
    """A named profile (``paper``, ``default``, ``quick``), with fields replaced by
    ``overrides``; unknown names or fields raise TensegrityInputError.

    Example:
        >>> get_profile("paper", epochs=60).epochs
        60
    """
    if isinstance(name, Profile):
        base = name
    elif name in PROFILES:
        base = PROFILES[name]
    else:
        raise _core.TensegrityInputError(
            f"profile: unknown {name!r}; known profiles are {', '.join(PROFILES)}"
        )
    unknown = set(overrides) - {f.name for f in dataclasses.fields(Profile)}
    if unknown:
        raise _core.TensegrityInputError(f"profile: unknown settings {sorted(unknown)}")
    return dataclasses.replace(base, **overrides) if overrides else base


# Data ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Split:
    """Row indices of the training, validation and test openings (test may be empty)."""

    train: NDArray[np.int64]
    validation: NDArray[np.int64]
    test: NDArray[np.int64]

    @property
    def report(self) -> NDArray[np.int64]:
        """The split results are reported on: test when there is one, else validation."""
        return self.test if len(self.test) else self.validation


def split_indices(count: int, profile: Profile, train_fraction: float = 1.0) -> Split:
    """Seeded split of ``count`` openings: test first, then validation : training.

    ``train_fraction`` keeps only that share of the training split (the overfitting study);
    validation and test stay the same.

    Example:
        >>> s = split_indices(120, get_profile("paper"))
        >>> len(s.train), len(s.validation), len(s.test)
        (100, 20, 0)
    """
    if not 0 < train_fraction <= 1:
        raise _core.TensegrityInputError(f"train_fraction: must be in (0, 1], got {train_fraction}")
    order = np.random.default_rng(profile.seed).permutation(count)
    n_test = int(round(profile.test_fraction * count))
    rest = order[n_test:]
    n_val = int(round(len(rest) * profile.validation_ratio / (1 + profile.validation_ratio)))
    train = rest[n_val:]
    train = train[: max(1, int(round(train_fraction * len(train))))]
    if len(train) == 0 or n_val == 0:
        raise _core.TensegrityInputError(f"arrays: {count} openings are too few to split")
    return Split(np.sort(train), np.sort(rest[:n_val]), np.sort(order[:n_test]))


def check_arrays(arrays: Mapping[str, NDArray], structure: Structure) -> dict[str, NDArray]:
    """Validate a ``training_arrays`` dict against ``structure``; returns float64/int copies.

    Keys: ``directions`` (K, 3), ``widths`` (K,), ``rest_lengths`` (K, k) actuated,
    ``positions`` (K, n, 3) body frame, optional ``sample_id`` (K,) of the label.

    Example:
        >>> import tensegrity_rs as tr
        >>> try:
        ...     check_arrays({"directions": np.ones((2, 3))}, tr.six_bar())
        ... except tr.TensegrityInputError as e:
        ...     print(e)
        arrays: missing widths, rest_lengths, positions
    """
    missing = [k for k in ("directions", "widths", "rest_lengths", "positions") if k not in arrays]
    if missing:
        raise _core.TensegrityInputError(f"arrays: missing {', '.join(missing)}")
    out = {k: np.asarray(arrays[k], dtype=np.float64) for k in ("rest_lengths", "positions")}
    a, h = np.asarray(arrays["directions"], float), np.asarray(arrays["widths"], float)
    count = len(h)
    k, n = len(structure.actuated_indices), structure.num_nodes
    if out["rest_lengths"].shape != (count, k) or out["positions"].shape != (count, n, 3):
        raise _core.TensegrityInputError(
            f"arrays: the dataset is not from this structure ({k} actuated members, {n} nodes):"
            f" rest_lengths {out['rest_lengths'].shape}, positions {out['positions'].shape}"
            f" for {count} openings"
        )
    from tensegrity_rs.openings import check_openings

    out["directions"], out["widths"] = check_openings(a, h)
    if "sample_id" in arrays:
        out["sample_id"] = np.asarray(arrays["sample_id"], dtype=np.int64)
    else:  # identify label configurations by their rest lengths
        out["sample_id"] = np.unique(out["rest_lengths"], axis=0, return_inverse=True)[1]
    return out


def _kmeans(points: NDArray, count: int, seed: int, iterations: int = 30) -> NDArray:
    rng = np.random.default_rng(seed)
    centres = points[rng.choice(len(points), size=min(count, len(points)), replace=False)]
    for _ in range(iterations):
        near = _nearest(points, centres)
        for c in range(len(centres)):
            members = points[near == c]
            if len(members):
                centres[c] = members.mean(axis=0)
    return centres


def _nearest(points: NDArray, centres: NDArray) -> NDArray[np.int64]:
    d = (points**2).sum(1)[:, None] - 2 * points @ centres.T + (centres**2).sum(1)[None, :]
    return d.argmin(axis=1)


def make_codec(
    arrays: dict[str, NDArray], split: Split, profile: Profile
) -> tuple[OutputCodec, NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Standardisation from the training split only, and the classification targets.

    Returns the codec, the standardised inputs (K, d) and outputs (K, k + 3n) of all
    openings, and the class of every opening (-1 where its label is not a training class).

    Example:
        >>> import tensegrity_rs as tr
        >>> rng = np.random.default_rng(0)
        >>> arr = check_arrays({"directions": rng.normal(size=(12, 3)),
        ...     "widths": np.full(12, 0.4), "rest_lengths": rng.random((12, 24)),
        ...     "positions": rng.random((12, 12, 3))}, tr.six_bar())
        >>> prof = get_profile("paper")
        >>> codec, x, y, cls = make_codec(arr, split_indices(12, prof), prof)
        >>> x.shape, y.shape, codec.prototypes.shape
        ((12, 4), (12, 60), (0, 0))
    """
    x = encode(arrays["directions"], arrays["widths"], profile.encoding)
    y = np.column_stack([arrays["rest_lengths"], arrays["positions"].reshape(len(x), -1)])
    tr = split.train
    in_mean, in_std = x[tr].mean(0), _safe_std(x[tr])
    out_mean, out_std = y[tr].mean(0), _safe_std(y[tr])
    xs, ys = (x - in_mean) / in_std, (y - out_mean) / out_std
    cls = np.full(len(x), -1, dtype=np.int64)
    protos = np.zeros((0, 0))
    if profile.head == "classification":
        ids = arrays["sample_id"]
        classes, first = np.unique(ids[tr], return_index=True)
        protos = ys[tr][first]
        if profile.classes and profile.classes < len(protos):
            protos = _kmeans(protos.copy(), profile.classes, profile.seed)
            cls = _nearest(ys, protos)
        else:
            pos = np.clip(np.searchsorted(classes, ids), 0, len(classes) - 1)
            cls = np.where(classes[pos] == ids, pos, -1)
    codec = OutputCodec(in_mean, in_std, out_mean, out_std, protos)
    return codec, xs, ys, cls


def _safe_std(v: NDArray) -> NDArray:
    s = v.std(axis=0)
    return np.where(s > 1e-12, s, 1.0)


def fit_sets(
    codec: OutputCodec, arrays: dict[str, NDArray], cls: NDArray, k: int, margin: float
) -> NDArray[np.bool_]:
    """(K, C) mask: class c's configuration fits opening i with clearance ``margin``
    (width along a_i at most (1 - margin) h_i), and every opening's own label class.

    Example:
        >>> codec = OutputCodec(np.zeros(1), np.ones(1), np.zeros(4), np.ones(4),
        ...     np.array([[0.0, 0, 0, 0], [0.0, 0, 0, 1]]))
        >>> arr = {"directions": np.array([[0, 0, 1.0]]), "widths": np.array([0.5])}
        >>> fit_sets(codec, arr, np.array([1]), 1, 0.0).tolist()
        [[True, True]]
    """
    protos = codec.prototypes * codec.out_std + codec.out_mean
    shapes = protos[:, k:].reshape(len(protos), -1, 3).astype(np.float32)
    a = arrays["directions"].astype(np.float32)
    limit = (1 - margin) * arrays["widths"]
    mask = np.zeros((len(a), len(protos)), dtype=bool)
    for s in range(0, len(a), 2048):
        proj = np.einsum("cnd,kd->kcn", shapes, a[s : s + 2048])
        mask[s : s + 2048] = proj.max(-1) - proj.min(-1) <= limit[s : s + 2048, None]
    rows = np.flatnonzero(cls >= 0)
    mask[rows, cls[rows]] = True
    return mask


# Training ---------------------------------------------------------------------------------
AccuracyFn = Callable[[NDArray[np.float64]], NDArray[np.float64]]
HISTORY_KEYS = ("train_loss", "train_mse", "val_loss", "val_mse", "val_accuracy")


@dataclass(repr=False)
class LayoutResult(Summary):
    """All repeats of one layout: the stacked network (best weights), histories, split.

    ``history[key]`` is (R, epochs_run) for ``train_loss``, ``train_mse``, ``val_loss``,
    ``val_mse`` and ``val_accuracy`` (NaN where not measured); MSEs are on standardised
    outputs, for either head (classification decodes to its class prototype).
    """

    layout: str
    hidden: tuple[int, ...]
    profile: Profile
    seeds: list[int]
    network: StackedMLP
    codec: OutputCodec
    split: Split
    structure: Structure
    history: dict[str, NDArray[np.float64]]
    best_epoch: NDArray[np.int64]
    seconds: float
    provenance: dict[str, Any]
    train_fraction: float = 1.0

    def _summary(self) -> dict[str, object]:
        val = self.history["val_mse"]
        at_best = val[np.arange(len(val)), self.best_epoch]
        acc = self.history["val_accuracy"]
        best_acc = np.nanmax(acc[np.isfinite(acc).any(axis=1)], axis=1)  # measured repeats
        sizes = (len(self.split.train), len(self.split.validation), len(self.split.test))
        return {
            "layout": self.layout,
            "profile": self.profile.name,
            "repeats": len(self.seeds),
            "epochs": val.shape[1],
            "best_epoch": span(self.best_epoch),
            "val_mse": span(at_best, ".3g"),
            "val_accuracy": span(best_acc, ".3g"),
            "train/val/test": "/".join(map(str, sizes)),
            "train_fraction": self.train_fraction,
            "seconds": f"{self.seconds:.3g}",
        }

    def predict(
        self, directions: NDArray, widths: NDArray
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Rest lengths (R, K, k) and positions (R, K, n, 3) of every repeat.

        Example: see :func:`train_layout`.
        """
        ys = _forward(
            self.network,
            self.codec,
            self.profile,
            encode(directions, widths, self.profile.encoding),
        )
        y = ys * self.codec.out_std + self.codec.out_mean
        k = len(self.structure.actuated_indices)
        return y[..., :k], y[..., k:].reshape(*y.shape[:2], -1, 3)

    def predictor(self, repeat: int | None = None) -> Predictor:
        """The Predictor of one repeat (default: the best validation accuracy, else MSE).

        Example: see :func:`train_layout`.
        """
        if repeat is None:
            acc = self.history["val_accuracy"]
            best = np.nanmax(acc, axis=1) if np.isfinite(acc).any() else None
            repeat = (
                int(np.argmax(best))
                if best is not None
                else int(np.argmin(self.history["val_mse"][:, -1]))
            )
        meta = {
            "profile": dataclasses.asdict(self.profile),
            "repeat": repeat,
            "seed": self.seeds[repeat],
            "best_epoch": int(self.best_epoch[repeat]),
            "train_fraction": self.train_fraction,
            "dataset": self.provenance,
        }
        return Predictor(
            self.structure,
            self.network.select(repeat),
            self.codec,
            self.profile.encoding,
            self.profile.head,
            self.profile.refine,
            meta,
        )


def _forward(net: StackedMLP, codec: OutputCodec, profile: Profile, x: NDArray) -> NDArray:
    p = next(net.parameters())
    xs = torch.as_tensor((x - codec.in_mean) / codec.in_std, dtype=p.dtype, device=p.device)
    # Float64 prototypes: a class decodes to its configuration exactly, not float32-rounded.
    protos = torch.as_tensor(codec.prototypes, dtype=torch.float64, device=p.device)
    with torch.no_grad():
        out = net(xs, chunk=profile.batch_size).double()
        return decode(out, profile.head, protos, profile.refine).cpu().numpy()


def default_device() -> torch.device:
    """CUDA when available, else the CPU.

    Example:
        >>> default_device().type in ("cpu", "cuda")
        True
    """
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def resolve_device(device: str | torch.device | None) -> torch.device:
    """The torch device to train on: ``None`` picks :func:`default_device`; ``"cpu"``,
    ``"cuda"`` or ``"cuda:N"`` must exist on this machine (TensegrityInputError otherwise).

    Example:
        >>> resolve_device("cpu")
        device(type='cpu')
    """
    if device is None:
        return default_device()
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise _core.TensegrityInputError(f"device: {device!r} is not a torch device ({e})") from e
    if dev.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise _core.TensegrityInputError(
                f"device: {device!r} asked for, but torch sees no CUDA GPU "
                f"(torch {torch.__version__}, CUDA build {torch.version.cuda})"
            )
        if dev.index is not None and dev.index >= count:
            raise _core.TensegrityInputError(f"device: {device!r}, but only {count} GPU(s)")
    elif dev.type != "cpu":
        raise _core.TensegrityInputError(f"device: must be cpu or cuda[:N], got {device!r}")
    return dev


def estimate_seconds(
    structure: Structure,
    arrays: Mapping[str, NDArray],
    layouts: list[str],
    profile: str | Profile,
    *,
    device: str | torch.device | None = None,
    steps: int = 5,
) -> dict[str, float]:
    """Estimated training time (s) of each layout, measured rather than guessed: a few
    timed training steps of the stacked network with all repeats (after a warm-up step;
    their median, so that one step slowed by other work on the machine does not count)
    and one validation forward pass, scaled to the profile's steps and epochs, plus the
    FK-verified validation accuracy every ``eval_every`` epochs (the time of one batch of
    solves, scaled to the repeats' predictions; a classifier's are at most one per class).

    Example:
        >>> import tensegrity_rs as tr
        >>> rng = np.random.default_rng(0)
        >>> arr = {"directions": rng.normal(size=(60, 3)), "widths": np.full(60, 0.6),
        ...        "rest_lengths": 0.25 + rng.uniform(-0.05, 0.05, (60, 24)),
        ...        "positions": rng.random((60, 12, 3))}
        >>> est = estimate_seconds(tr.six_bar(), arr, ["10"], get_profile("quick", epochs=2))
        >>> sorted(est), est["10"] > 0
        (['10'], True)
    """
    from tensegrity_rs.equilibrium import solve_equilibrium

    prof = get_profile(profile)
    data = check_arrays(arrays, structure)
    split = split_indices(len(data["widths"]), prof)
    codec, xs, ys, cls = make_codec(data, split, prof)
    dev = resolve_device(device)
    steps_per_epoch = -(-len(split.train) // prof.batch_size)
    n_out = _output_size(prof, codec, ys.shape[1])
    fk = 0.0
    if prof.eval_every:
        sample = data["rest_lengths"][split.validation[:256]]
        t0 = time.perf_counter()
        solve_equilibrium(structure, structure.full_rest_lengths(sample))
        per_solve = (time.perf_counter() - t0) / len(sample)
        solves = prof.repeats * len(split.validation)
        if prof.head == "classification":
            solves = min(solves, len(codec.prototypes))
        fk = per_solve * solves * (prof.epochs // prof.eval_every)
    rng = np.random.default_rng(0)
    xv = torch.as_tensor(xs[split.validation], dtype=torch.float32, device=dev)
    protos = torch.as_tensor(codec.prototypes, dtype=torch.float32, device=dev)
    out = {}
    for layout in layouts:
        name, hidden = get_layout(layout)
        net = StackedMLP(list(range(prof.repeats)), xs.shape[1], hidden, n_out).to(dev)
        opt = torch.optim.RMSprop(net.parameters(), lr=prof.learning_rate)
        rows = rng.choice(split.train, (prof.repeats, min(prof.batch_size, len(split.train))))
        xb = torch.as_tensor(xs[rows], dtype=torch.float32, device=dev)
        yb = torch.as_tensor(ys[rows], dtype=torch.float32, device=dev)
        cb = torch.as_tensor(cls[rows], device=dev)
        times = []
        for _ in range(steps + 1):  # the first step warms up kernels and allocations
            _synchronise(dev)
            t0 = time.perf_counter()
            loss = _loss(net(xb), yb, cb, protos, prof)
            opt.zero_grad(set_to_none=True)
            loss.sum().backward()
            opt.step()
            _synchronise(dev)
            times.append(time.perf_counter() - t0)
        t_step = float(np.median(times[1:]))  # robust to a step slowed by other work
        t0 = time.perf_counter()
        with torch.no_grad():
            net(xv, chunk=prof.batch_size)
        _synchronise(dev)
        t_val = time.perf_counter() - t0
        out[name] = (t_step * steps_per_epoch + t_val) * prof.epochs + fk
    return out


def _output_size(prof: Profile, codec: OutputCodec, outputs: int) -> int:
    """Network outputs: the regressed vector, or one logit per class (plus the residual)."""
    if prof.head == "regression":
        return outputs
    return len(codec.prototypes) + (outputs if prof.refine else 0)


def _synchronise(dev: torch.device) -> None:
    if dev.type == "cuda":
        torch.cuda.synchronize(dev)


def train_layout(
    structure: Structure,
    arrays: Mapping[str, NDArray],
    layout: str | tuple[int, ...],
    profile: str | Profile = "default",
    *,
    train_fraction: float = 1.0,
    vectorise: bool = True,
    device: str | torch.device | None = None,
    dtype: torch.dtype = torch.float32,
    progress: bool = False,
    provenance: Mapping[str, Any] | None = None,
) -> LayoutResult:
    """Train all repeats of one Table-1 layout on labelled openings.

    ``arrays`` is a ``training_arrays`` dict (see :func:`check_arrays`). With
    ``vectorise=False`` the repeats train one after another (the reference the benchmark
    and tests compare against); the numbers are the same.

    Example:
        >>> import tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> rng = np.random.default_rng(0)
        >>> u = 0.25 + rng.uniform(-0.05, 0.05, (60, 24))
        >>> eq = tr.solve_equilibrium(s, s.full_rest_lengths(u))
        >>> arr = {"directions": rng.normal(size=(60, 3)), "widths": np.full(60, 0.6),
        ...        "rest_lengths": u, "positions": eq.positions}
        >>> res = train_layout(s, arr, "10", get_profile("quick", epochs=2, head="regression"))
        >>> res.history["val_mse"].shape, res.predict(arr["directions"], arr["widths"])[0].shape
        ((2, 2), (2, 60, 24))
    """
    name, hidden = get_layout(layout)
    prof = get_profile(profile)
    data = check_arrays(arrays, structure)
    split = split_indices(len(data["widths"]), prof, train_fraction)
    codec, xs, ys, cls = make_codec(data, split, prof)
    dev = resolve_device(device)
    seeds = [prof.seed * 1000 + r for r in range(prof.repeats)]
    n_out = _output_size(prof, codec, ys.shape[1])

    accuracy_fn = None
    if prof.eval_every:
        val = split.validation
        k = len(structure.actuated_indices)

        def accuracy_fn(pred: NDArray) -> NDArray:
            rest = (pred[..., :k] * codec.out_std[:k]) + codec.out_mean[:k]
            return fk_accuracy(structure, rest, data["directions"][val], data["widths"][val])

    fit = None
    if prof.target == "fit_set":
        fit = fit_sets(codec, data, cls, len(structure.actuated_indices), prof.fit_margin)
    t0 = time.perf_counter()
    groups = [seeds] if vectorise else [[s] for s in seeds]
    parts = []
    for group in tqdm(groups, desc=f"{name} repeats", disable=not progress or vectorise):
        net = StackedMLP(group, xs.shape[1], hidden, n_out, dtype).to(dev)
        parts.append(
            _fit(
                net,
                xs,
                ys,
                cls,
                codec,
                split,
                prof,
                group,
                accuracy_fn,
                progress and vectorise,
                fit,
            )
        )
    seconds = time.perf_counter() - t0
    nets, hists, best = zip(*parts, strict=True)
    net = nets[0] if len(nets) == 1 else _concat(nets, xs.shape[1], hidden, n_out, dtype, dev)
    history = {key: _stack_ragged([h[key] for h in hists]) for key in HISTORY_KEYS}
    return LayoutResult(
        name,
        hidden,
        prof,
        seeds,
        net,
        codec,
        split,
        structure,
        history,
        np.concatenate(best),
        seconds,
        dict(provenance or {}),
        train_fraction,
    )


def _stack_ragged(parts: list[NDArray]) -> NDArray:
    width = max(p.shape[1] for p in parts)
    out = np.full((sum(len(p) for p in parts), width), np.nan)
    row = 0
    for p in parts:
        out[row : row + len(p), : p.shape[1]] = p
        row += len(p)
    return out


def _concat(nets, n_in, hidden, n_out, dtype, dev) -> StackedMLP:
    out = StackedMLP([0] * sum(n.repeats for n in nets), n_in, hidden, n_out, dtype).to(dev)
    with torch.no_grad():
        for i, p in enumerate(out.parameters()):
            p.copy_(torch.cat([list(n.parameters())[i] for n in nets]))
    return out


def _mse(pred: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    """Per-repeat mean squared error (R,); ``y`` is (R, B, D) or shared (B, D)."""
    return torch.nn.functional.mse_loss(pred, y.expand_as(pred), reduction="none").mean(dim=(1, 2))


def _loss(
    out: torch.Tensor,
    y: torch.Tensor,
    cls: torch.Tensor,
    protos: torch.Tensor,
    prof: Profile,
    fit: torch.Tensor | None = None,
) -> torch.Tensor:
    """Per-repeat training loss (R,) of a batch; ``fit`` (R, B, C) masks the fit sets."""
    if prof.head == "regression":
        return _mse(out, y)
    c = protos.shape[0]
    cls = cls.expand(out.shape[0], -1) if cls.ndim == 1 else cls
    logits = out[..., :c]
    if fit is not None:
        fit = fit.expand(out.shape[0], -1, -1) if fit.ndim == 2 else fit
        inside = torch.logsumexp(logits.masked_fill(~fit, float("-inf")), dim=-1)
        return (torch.logsumexp(logits, dim=-1) - inside).mean(dim=1)
    ce = torch.nn.functional.cross_entropy(
        logits.reshape(-1, c), cls.reshape(-1), reduction="none", ignore_index=-1
    ).reshape(cls.shape)
    valid = (cls >= 0).to(out.dtype)
    loss = (ce * valid).sum(1) / valid.sum(1).clamp(min=1)
    if prof.refine:
        residual = y - protos[cls.clamp(min=0)]
        loss = loss + _mse(out[..., c:], residual)
    return loss


def _fit(
    net: StackedMLP,
    xs: NDArray,
    ys: NDArray,
    cls: NDArray,
    codec: OutputCodec,
    split: Split,
    prof: Profile,
    seeds: list[int],
    accuracy_fn: AccuracyFn | None,
    progress: bool,
    fit: NDArray[np.bool_] | None = None,
) -> tuple[StackedMLP, dict[str, NDArray], NDArray[np.int64]]:
    p0 = next(net.parameters())
    dev, dt = p0.device, p0.dtype

    def tensors(idx: NDArray) -> tuple[torch.Tensor, ...]:
        return (
            torch.as_tensor(xs[idx], dtype=dt, device=dev),
            torch.as_tensor(ys[idx], dtype=dt, device=dev),
            torch.as_tensor(cls[idx], device=dev),
        )

    xt, yt, ct = tensors(split.train)
    xv, yv, cv = tensors(split.validation)
    protos = torch.as_tensor(codec.prototypes, dtype=dt, device=dev)
    ft = fv = None
    if fit is not None:
        ft = torch.as_tensor(fit[split.train], device=dev)
        fv = torch.as_tensor(fit[split.validation], device=dev)
    opt_cls = torch.optim.RMSprop if prof.optimizer == "rmsprop" else torch.optim.Adam
    opt = opt_cls(net.parameters(), lr=prof.learning_rate)
    gens = [torch.Generator(device="cpu").manual_seed(s + SHUFFLE_SEED_OFFSET) for s in seeds]
    r, n = len(seeds), len(split.train)
    hist = {key: np.full((r, prof.epochs), np.nan) for key in HISTORY_KEYS}
    best_acc = np.full(r, -np.inf)
    best_epoch = np.full(r, prof.epochs - 1, dtype=np.int64)
    best_state = [p.detach().clone() for p in net.parameters()]
    stopping = prof.early_stopping == "accuracy"
    bar = tqdm(range(prof.epochs), desc="epochs", disable=not progress, leave=False)
    epoch = 0
    for epoch in bar:
        net.train()
        perms = torch.stack([torch.randperm(n, generator=g, device="cpu") for g in gens]).to(dev)
        tot_loss = torch.zeros(r, dtype=torch.float64, device=dev)
        tot_mse = torch.zeros(r, dtype=torch.float64, device=dev)
        for start in range(0, n, prof.batch_size):
            idx = perms[:, start : start + prof.batch_size]
            flat = idx.reshape(-1)
            xb = xt.index_select(0, flat).view(r, -1, xt.shape[1])
            yb = yt.index_select(0, flat).view(r, -1, yt.shape[1])
            out = net(xb)
            fb = None if ft is None else ft.index_select(0, flat).view(r, -1, ft.shape[1])
            loss = _loss(out, yb, ct.index_select(0, flat).view(r, -1), protos, prof, fb)
            opt.zero_grad(set_to_none=True)
            loss.sum().backward()
            opt.step()
            with torch.no_grad():
                w = idx.shape[1]
                tot_loss += loss.detach().double() * w
                if prof.head == "regression":
                    tot_mse += loss.detach().double() * w
                else:
                    pred = decode(out.detach(), prof.head, protos, prof.refine)
                    tot_mse += _mse(pred, yb).double() * w
        net.eval()
        with torch.no_grad():
            out = net(xv, chunk=prof.batch_size)
            pred = decode(out, prof.head, protos, prof.refine)
            hist["val_loss"][:, epoch] = _loss(out, yv, cv, protos, prof, fv).double().cpu().numpy()
            hist["val_mse"][:, epoch] = _mse(pred, yv).double().cpu().numpy()
        hist["train_loss"][:, epoch] = (tot_loss / n).cpu().numpy()
        hist["train_mse"][:, epoch] = (tot_mse / n).cpu().numpy()
        if accuracy_fn is not None and (epoch + 1) % prof.eval_every == 0:
            acc = accuracy_fn(pred.double().cpu().numpy())
            hist["val_accuracy"][:, epoch] = acc
            better = acc > best_acc
            if stopping and better.any():
                rows = torch.as_tensor(np.flatnonzero(better), device=dev)
                with torch.no_grad():
                    for b, p in zip(best_state, net.parameters(), strict=True):
                        b[rows] = p[rows]
            if stopping:
                best_epoch[better] = epoch
            best_acc = np.maximum(best_acc, acc)
            bar.set_postfix(
                val_mse=f"{hist['val_mse'][:, epoch].mean():.4f}", val_acc=f"{acc.mean():.4f}"
            )
            if stopping and prof.patience and (epoch - best_epoch).min() >= prof.patience:
                break
        else:
            bar.set_postfix(val_mse=f"{hist['val_mse'][:, epoch].mean():.4f}")
    if stopping and np.isfinite(best_acc).all():
        with torch.no_grad():
            for b, p in zip(best_state, net.parameters(), strict=True):
                p.copy_(b)
    else:
        best_epoch[:] = epoch
    hist = {k: v[:, : epoch + 1] for k, v in hist.items()}
    return net, hist, best_epoch
