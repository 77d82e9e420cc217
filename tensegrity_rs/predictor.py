"""The learned deformation predictor: opening (a, h) -> actuated rest lengths and body-frame shape.

The network is a dense ReLU net (:class:`StackedMLP`) that holds ``R`` independent copies of
its weights with a leading repeat axis, so the repeats of one Table-1 layout train together
with batched matrix products. A trained repeat becomes a :class:`Predictor`, which users
load and call; it always returns the output the paper asks for (rest lengths and shape),
whichever head (regression or classification over label configurations) produced it.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
import torch
from numpy.typing import ArrayLike, NDArray
from torch import nn

from tensegrity_rs import _core
from tensegrity_rs._checks import DEFAULTS, structure_arg
from tensegrity_rs.openings import check_openings
from tensegrity_rs.structure import Structure

if TYPE_CHECKING:
    from tensegrity_rs.datasets import Pool
    from tensegrity_rs.morphing import MorphResult

Encoding = Literal["raw", "sign_invariant"]
Head = Literal["regression", "classification"]
ENCODINGS: tuple[str, ...] = ("raw", "sign_invariant")
HEADS: tuple[str, ...] = ("regression", "classification")
CHECKPOINT_VERSION = 2
# Version 1 stored a Python fingerprint of rounded values in place of the Rust digest; its
# structure is still verified on load (Structure.from_nominal), its fingerprint is ignored.
READABLE_CHECKPOINT_VERSIONS = (1, 2)


def encode(directions: ArrayLike, widths: ArrayLike, encoding: Encoding) -> NDArray[np.float64]:
    """Network input features of openings, (K, 4) for ``raw`` or (K, 7) for ``sign_invariant``.

    ``raw`` is ``(a_x, a_y, a_z, h)``, the paper's input. The opening with normal ``-a`` is
    the same slab, so ``sign_invariant`` feeds the upper triangle of ``a a^T``
    ``(a_x^2, a_y^2, a_z^2, a_x a_y, a_x a_z, a_y a_z)`` and ``h``: a smooth function of the
    opening itself, identical for ``a`` and ``-a``.

    Example:
        >>> f = encode([[0.6, 0.0, 0.8], [-0.6, 0.0, -0.8]], [0.4, 0.4], "sign_invariant")
        >>> bool((f[0] == f[1]).all()), f.shape
        (True, (2, 7))
    """
    a, h = check_openings(directions, widths)
    if encoding == "raw":
        return np.column_stack([a, h])
    if encoding == "sign_invariant":
        i, j = np.triu_indices(3)
        order = np.argsort(i != j, kind="stable")  # squares first, then the cross terms
        return np.column_stack([a[:, i[order]] * a[:, j[order]], h])
    raise _core.TensegrityInputError(f"encoding: unknown {encoding!r}; known: {ENCODINGS}")


def encoded_size(encoding: Encoding) -> int:
    """Number of input features of ``encoding``.

    Example:
        >>> encoded_size("raw"), encoded_size("sign_invariant")
        (4, 7)
    """
    return int(encode(np.array([[0.0, 0.0, 1.0]]), np.array([1.0]), encoding).shape[1])


def init_layers(seed: int, sizes: list[int], dtype: torch.dtype) -> list[tuple[torch.Tensor, ...]]:
    """Weights ``(fan_in, fan_out)`` and biases ``(fan_out,)`` of one repeat, seeded.

    The same uniform ``+-1/sqrt(fan_in)`` law as ``torch.nn.Linear``, drawn from a generator
    seeded by ``seed`` alone, so a repeat's start does not depend on its neighbours.

    Example:
        >>> [w.shape for w, b in init_layers(0, [4, 10, 3], torch.float64)]
        [torch.Size([4, 10]), torch.Size([10, 3])]
    """
    # Drawn on the CPU whatever the training device: the same seed, the same start anywhere.
    gen = torch.Generator(device="cpu").manual_seed(int(seed))
    layers = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
        bound = 1.0 / math.sqrt(fan_in)
        w = (
            torch.rand(fan_in, fan_out, generator=gen, dtype=torch.float64, device="cpu") * 2 - 1
        ) * bound
        b = (torch.rand(fan_out, generator=gen, dtype=torch.float64, device="cpu") * 2 - 1) * bound
        layers.append((w.to(dtype), b.to(dtype)))
    return layers


class StackedMLP(nn.Module):
    """``R`` independent dense ReLU nets with a leading repeat axis (batched matmuls).

    ``forward`` maps (R, B, in) or shared (B, in) inputs to (R, B, out). Each repeat is
    initialised by :func:`init_layers` from its own seed.

    Example:
        >>> net = StackedMLP([0, 1], 4, (10, 10), 3)
        >>> net(torch.zeros(5, 4)).shape
        torch.Size([2, 5, 3])
    """

    def __init__(
        self,
        seeds: list[int],
        n_in: int,
        hidden: tuple[int, ...],
        n_out: int,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        sizes = [n_in, *hidden, n_out]
        per_repeat = [init_layers(s, sizes, dtype) for s in seeds]
        self.weights = nn.ParameterList(
            [
                nn.Parameter(torch.stack([r[i][0] for r in per_repeat]))
                for i in range(len(hidden) + 1)
            ]
        )
        self.biases = nn.ParameterList(
            [
                nn.Parameter(torch.stack([r[i][1] for r in per_repeat])[:, None, :])
                for i in range(len(hidden) + 1)
            ]
        )

    @property
    def repeats(self) -> int:
        """Number of stacked repeats R."""
        return int(self.weights[0].shape[0])

    def forward(self, x: torch.Tensor, chunk: int = 0) -> torch.Tensor:
        """(R, B, out) from (R, B, in) or shared (B, in) inputs. ``chunk`` > 0 runs the
        samples in pieces of that many, so that a large evaluation batch keeps each
        layer's activations in cache (the same numbers up to round-off).
        """
        if x.ndim == 2:
            x = x.expand(self.repeats, -1, -1)
        if 0 < chunk < x.shape[1]:
            return torch.cat([self(x[:, s : s + chunk]) for s in range(0, x.shape[1], chunk)], 1)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            # Fused bias and in-place ReLU: baddbmm's backward needs its inputs, not its
            # output, so overwriting the output is safe and saves two passes over memory.
            x = torch.baddbmm(b, x, w)
            if i < last:
                x = torch.relu_(x)
        return x

    def select(self, repeat: int) -> StackedMLP:
        """A single-repeat copy (R = 1) of repeat ``repeat``.

        Example:
            >>> StackedMLP([0, 1, 2], 4, (10,), 3).select(1).repeats
            1
        """
        out = StackedMLP([0], self.weights[0].shape[1], self.hidden, self.weights[-1].shape[2])
        with torch.no_grad():
            for dst, src in zip(out.parameters(), self.parameters(), strict=True):
                dst.data = src.data[repeat : repeat + 1].detach().clone()
        return out

    @property
    def hidden(self) -> tuple[int, ...]:
        """Hidden layer sizes."""
        return tuple(int(w.shape[2]) for w in self.weights[:-1])


@dataclass(frozen=True)
class OutputCodec:
    """Standardisation of inputs and outputs (training-split statistics) and the class table.

    Outputs are the actuated rest lengths (k) then the flat body-frame positions (3n).
    ``prototypes`` (C, k + 3n), standardised, are the label configurations of the
    classification head; empty for regression.
    """

    in_mean: NDArray[np.float64]
    in_std: NDArray[np.float64]
    out_mean: NDArray[np.float64]
    out_std: NDArray[np.float64]
    prototypes: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))

    def state(self) -> dict[str, torch.Tensor]:
        return {k: torch.as_tensor(np.asarray(v)) for k, v in self.__dict__.items()}

    @classmethod
    def from_state(cls, state: dict[str, torch.Tensor]) -> OutputCodec:
        return cls(**{k: state[k].numpy().astype(np.float64) for k in cls.__dataclass_fields__})


def decode(out: torch.Tensor, head: Head, prototypes: torch.Tensor, refine: bool) -> torch.Tensor:
    """Standardised predictions (..., k + 3n) from the raw network output.

    Regression: the output itself. Classification: the prototype of the most likely class,
    plus the regressed residual when ``refine`` (the last k + 3n outputs).

    Example:
        >>> p = torch.tensor([[0.0, 0.0], [1.0, 2.0]])
        >>> decode(torch.tensor([[0.1, 0.9]]), "classification", p, False).tolist()
        [[1.0, 2.0]]
    """
    if head == "regression":
        return out
    c = prototypes.shape[0]
    pred = prototypes[out[..., :c].max(dim=-1).indices]  # max() is faster than argmax()
    if refine:
        pred = pred + out[..., c:]
    return pred


def structure_description(structure: Structure) -> dict[str, Any]:
    """JSON-ready description of a structure: its arrays and its digest.

    The digest is :attr:`Structure.digest` (the Rust core's SHA-256 of the exact model
    data); the nominal positions are stored so that loading rebuilds the structure without
    solving (:meth:`Structure.from_nominal`).

    Example:
        >>> import tensegrity_rs as tr
        >>> d = structure_description(tr.six_bar())
        >>> d["num_nodes"], d["num_actuated"], d["digest"][:7]
        (12, 24, 'sha256:')
    """
    return {
        "num_nodes": structure.num_nodes,
        "num_members": structure.num_members,
        "num_actuated": len(structure.actuated_indices),
        "members": structure.members.tolist(),
        "is_rod": structure.is_rod.tolist(),
        "stiffness": structure.stiffness.tolist(),
        "rest_lengths": structure.rest_lengths.tolist(),
        "actuated": structure.actuated.tolist(),
        "nominal_positions": structure.nominal_positions.tolist(),
        "rod_radius": structure.rod_radius,
        "actuator_limits": list(structure.actuator_limits),
        "digest": structure.digest,
    }


class Predictor:
    """A trained opening -> (rest lengths, shape) predictor for one structure.

    Build one with :func:`tensegrity_rs.training.train_layout` (``result.predictor()``) or
    :meth:`Predictor.load`; call :meth:`predict`.

    Example:
        >>> import tensegrity_rs as tr, numpy as np
        >>> s = tr.six_bar()
        >>> net = StackedMLP([0], 7, (10,), 24 + 36)
        >>> codec = OutputCodec(np.zeros(7), np.ones(7), np.zeros(60), np.ones(60))
        >>> p = Predictor(s, net, codec, "sign_invariant", "regression")
        >>> u, r = p.predict([[0.0, 0.0, 1.0]], [0.45])
        >>> u.shape, r.shape
        ((1, 24), (1, 12, 3))
    """

    def __init__(
        self,
        structure: Structure,
        network: StackedMLP,
        codec: OutputCodec,
        encoding: Encoding,
        head: Head,
        refine: bool = False,
        metadata: dict[str, Any] | None = None,
    ) -> None:
        if network.repeats != 1:
            raise _core.TensegrityInputError(
                f"network: a predictor holds one repeat, got {network.repeats}; use select()"
            )
        if head not in HEADS:
            raise _core.TensegrityInputError(f"head: unknown {head!r}; known: {HEADS}")
        encoded_size(encoding)  # validates the encoding
        self.structure = structure
        self.network = network.cpu().eval()
        self.codec = codec
        self.encoding = encoding
        self.head = head
        self.refine = bool(refine)
        self.metadata = dict(metadata or {})
        self._structure_desc = structure_description(structure)

    @property
    def hidden(self) -> tuple[int, ...]:
        """Hidden layer sizes of the network."""
        return self.network.hidden

    def predict(
        self, directions: ArrayLike, widths: ArrayLike
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Actuated rest lengths (K, k) and body-frame positions (K, n, 3) for K openings.

        A single opening ((3,) and a scalar) gives unbatched (k,) and (n, 3). Normals need
        not be unit; a zero normal or a non-positive width raises TensegrityInputError.

        Example: see the class docstring.
        """
        single = np.ndim(directions) == 1
        x = encode(directions, widths, self.encoding)
        c = self.codec
        xs = torch.as_tensor((x - c.in_mean) / c.in_std, dtype=self.network.weights[0].dtype)
        protos = torch.as_tensor(c.prototypes, dtype=torch.float64)  # exact configurations
        with torch.no_grad():
            ys = decode(self.network(xs)[0].double(), self.head, protos, self.refine).numpy()
        y = ys * c.out_std + c.out_mean
        k = self._structure_desc["num_actuated"]
        rest, pos = y[:, :k], y[:, k:].reshape(len(y), -1, 3)
        return (rest[0], pos[0]) if single else (rest, pos)

    def check_structure(self, structure: Structure, what: str = "structure") -> None:
        """Raise TensegrityInputError unless ``structure`` is the one the model was trained on.

        Example:
            >>> import tensegrity_rs as tr
            >>> p = Predictor(tr.six_bar(), StackedMLP([0], 4, (3,), 60),
            ...               OutputCodec(*(np.zeros(4), np.ones(4), np.zeros(60), np.ones(60))),
            ...               "raw", "regression")
            >>> try:
            ...     p.check_structure(tr.prism(3))
            ... except tr.TensegrityInputError as e:
            ...     print(str(e)[:52])
            structure: not the structure this predictor was trai
        """
        field = self.structure.difference(structure_arg(structure, what))
        if field is not None:
            mine = self._structure_desc
            raise _core.TensegrityInputError(
                f"{what}: not the structure this predictor was trained on (its {field} "
                f"differs; model: {mine['num_nodes']} nodes, {mine['num_members']} members, "
                f"{mine['num_actuated']} actuated; given: {structure.num_nodes} nodes, "
                f"{structure.num_members} members, {len(structure.actuated_indices)} actuated)"
            )

    def morph(
        self,
        directions: ArrayLike,
        widths: ArrayLike,
        *,
        pool: Pool | None = None,
        margin: float = DEFAULTS["morph"]["margin"],
        bounds: tuple[float, float] | None = None,
        threads: int | None = None,
        explain: bool = False,
    ) -> MorphResult:
        """Certified morphing: network proposal, FK, check, repair, pool fallback.

        The network's rest lengths are solved from the nominal shape and checked (converged,
        stable, width along ``a`` at most ``h``); a failed check is repaired with the
        equilibrium's sensitivity to the rest lengths, and, with a ``pool``, retried from
        the nearest fitting pool configuration. Every returned configuration with
        ``fitted`` True is verified; otherwise the result says "cannot fit" with the
        narrowest width reached, and with ``explain`` the robot's limit along that direction
        (``limit``). See :func:`tensegrity_rs.morphing.certify`.

        Example: see ``tests/test_predictor.py``.
        """
        from tensegrity_rs.morphing import certify, pool_proposer

        a, h = check_openings(directions, widths)
        rest, _ = self.predict(a, h)
        fallbacks = None
        if pool is not None:
            self.check_structure(pool.structure, "pool")
            fallbacks = pool_proposer(pool)(a, h)
        return certify(
            self.structure, self.structure.full_rest_lengths(rest), a, h,
            fallbacks=fallbacks, margin=margin, bounds=bounds, threads=threads,
            explain=explain, pool=pool,
        )  # fmt: skip

    # Checkpoints ------------------------------------------------------------------------
    def save(self, path: str | Path) -> Path:
        """Write ``path/weights.pt`` (torch state dict) and ``path/metadata.json``.

        Example:
            >>> import tempfile, tensegrity_rs as tr
            >>> p = Predictor(tr.six_bar(), StackedMLP([0], 4, (3,), 60),
            ...               OutputCodec(*(np.zeros(4), np.ones(4), np.zeros(60), np.ones(60))),
            ...               "raw", "regression")
            >>> d = p.save(tempfile.mkdtemp() + "/model")
            >>> Predictor.load(d).hidden
            (3,)
        """
        from tensegrity_rs import __version__

        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        state = {f"network.{k}": v for k, v in self.network.state_dict().items()}
        state.update({f"codec.{k}": v for k, v in self.codec.state().items()})
        torch.save(state, path / "weights.pt")
        meta = {
            "checkpoint_version": CHECKPOINT_VERSION,
            "package_version": __version__,
            "layout": list(self.hidden),
            "encoding": self.encoding,
            "head": self.head,
            "refine": self.refine,
            "num_inputs": encoded_size(self.encoding),
            "num_outputs": int(self.network.weights[-1].shape[2]),
            "dtype": str(self.network.weights[0].dtype).removeprefix("torch."),
            "structure": self._structure_desc,
            **{k: v for k, v in self.metadata.items() if k not in _RESERVED},
        }
        (path / "metadata.json").write_text(json.dumps(meta, indent=1, default=_jsonable))
        return path

    @classmethod
    def load(cls, path: str | Path) -> Predictor:
        """Load a checkpoint written by :meth:`save`; missing or corrupt files raise
        TensegrityInputError naming the file.

        Example: see :meth:`save`.
        """
        path = Path(path)
        meta_file, weights_file = path / "metadata.json", path / "weights.pt"
        for f in (meta_file, weights_file):
            if not f.is_file():
                raise _core.TensegrityInputError(f"path: checkpoint file {f} does not exist")
        try:
            meta = json.loads(meta_file.read_text())
            version = meta["checkpoint_version"]
            if version not in READABLE_CHECKPOINT_VERSIONS:
                raise ValueError(
                    f"checkpoint_version {version!r}; this package reads versions "
                    f"{READABLE_CHECKPOINT_VERSIONS}"
                )
            desc = meta["structure"]
            structure = Structure.from_nominal(
                desc["members"],
                desc["is_rod"],
                desc["stiffness"],
                desc["rest_lengths"],
                desc["nominal_positions"],
                desc["actuated"],
                # Checkpoints from before the rules carry none: the defaults.
                rod_radius=desc.get("rod_radius"),
                actuator_limits=desc.get("actuator_limits"),
            )
            hidden = tuple(int(v) for v in meta["layout"])
            head, encoding, refine = meta["head"], meta["encoding"], bool(meta["refine"])
            dtype = getattr(torch, meta["dtype"])
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            raise _core.TensegrityInputError(
                f"path: {meta_file} is not a valid predictor metadata file ({exc!r})"
            ) from exc
        try:
            state = torch.load(weights_file, map_location="cpu", weights_only=True)
            net = StackedMLP([0], int(meta["num_inputs"]), hidden, int(meta["num_outputs"]), dtype)
            net.load_state_dict(
                {
                    k.removeprefix("network."): v
                    for k, v in state.items()
                    if k.startswith("network.")
                }
            )
            codec = OutputCodec.from_state(
                {k.removeprefix("codec."): v for k, v in state.items() if k.startswith("codec.")}
            )
        except Exception as exc:  # torch raises many types for a corrupt file
            raise _core.TensegrityInputError(
                f"path: {weights_file} is not a valid predictor weights file ({exc!r})"
            ) from exc
        tensors = [*net.state_dict().items(), *codec.state().items()]
        bad = [name for name, value in tensors if not torch.isfinite(value).all()]
        if bad:
            raise _core.TensegrityInputError(
                f"path: {weights_file} holds non-finite values (NaN or inf) in {bad[0]}"
            )
        if version >= 2 and structure.digest != desc.get("digest"):
            raise _core.TensegrityInputError(
                f"path: {meta_file} describes a structure that does not match its digest"
            )
        if codec.out_mean.shape[0] != desc["num_actuated"] + 3 * desc["num_nodes"]:
            raise _core.TensegrityInputError(f"path: {weights_file} does not match its metadata")
        extra = {k: v for k, v in meta.items() if k not in _RESERVED}
        return cls(structure, net, codec, encoding, head, refine, extra)


_RESERVED = {
    "checkpoint_version",
    "package_version",
    "layout",
    "encoding",
    "head",
    "refine",
    "num_inputs",
    "num_outputs",
    "dtype",
    "structure",
}


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    return str(obj)
