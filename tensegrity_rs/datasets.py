"""Datasets: pools of equilibria, direct- and inverse-fitting openings, Parquet with polars.

Three kinds of file share one layout (``docs/dataset-schema.md``): a *pool* of equilibria
from random actuated rest lengths, *openings* labelled by direct fitting (eq. 10), and
*inverse* openings, each pool configuration with its tightest opening (eq. 11). Sampling,
solving and labelling run in Rust, the same code the ``tensegrity-gen`` CLI runs, so the
Python API and the CLI write identical tables and metadata for the same seed; every sample
draws from its own random stream, so neither threads nor shards change the result.

Example:
    >>> import tensegrity_rs as tr
    >>> pool = tr.generate_pool(tr.six_bar(), 64, seed=1, progress=False)
    >>> labels = tr.label_openings(pool, 32, seed=2, progress=False)
    >>> arrays = tr.training_arrays(labels, pool)
    >>> arrays["rest_lengths"].shape[1], arrays["positions"].shape[1:]
    (24, (12, 3))
"""

from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Literal

import numpy as np
import polars as pl
from numpy.typing import ArrayLike, NDArray
from tqdm.auto import tqdm

from tensegrity_rs import _core
from tensegrity_rs._checks import (
    DEFAULTS,
    SEED_MAX,
    flag,
    floats,
    integer,
    pair,
    real,
    structure_arg,
)
from tensegrity_rs._checks import threads as _threads
from tensegrity_rs._summary import Summary, fraction, span
from tensegrity_rs.structure import Structure

METADATA_KEY = "tensegrity_rs"
"""The Parquet key-value metadata key that holds the provenance JSON."""

_Error = _core.TensegrityInputError
_SCALARS = {
    "UInt64": pl.UInt64(),
    "UInt32": pl.UInt32(),
    "Float64": pl.Float64(),
    "Boolean": pl.Boolean(),
    "String": pl.String(),
}
_ARRAY = "Array["


def _dtype(name: str) -> pl.DataType:
    """The polars dtype of a schema dtype name (``Float64``, ``Array[Boolean, k]``, ...)."""
    if name.startswith(_ARRAY):
        inner, _, size = name[len(_ARRAY) : -1].partition(", ")
        return pl.Array(_SCALARS[inner], int(size))
    return _SCALARS[name]


def _schema(kind: str, structure: Structure) -> dict[str, pl.DataType]:
    """The columns and polars dtypes of a file of ``kind``: the schema the Rust core owns
    (docs/dataset-schema.md)."""
    return {name: _dtype(dtype) for name, dtype, _ in _core.dataset_schema(kind, structure._core)}


def _dtype_name(dtype: pl.DataType) -> str:
    """A polars dtype by the name the schema gives dtypes (``UInt64``, ``Array[Float64, k]``)."""
    if isinstance(dtype, pl.Array) and len(dtype.shape) == 1:
        return f"Array[{dtype.inner}, {dtype.size}]"
    return str(dtype)


def _frame(
    kind: str,
    structure: Structure,
    columns: dict[str, Any],
    valid: dict[str, NDArray[np.bool_]],
) -> pl.DataFrame:
    """A frame of ``kind`` from a job's columns, null where ``valid`` says a row is absent."""
    schema = _schema(kind, structure)
    frame = pl.DataFrame(
        [pl.Series(name, columns[name], dtype=dtype) for name, dtype in schema.items()]
    )
    return frame.with_columns(
        pl.when(pl.Series(present)).then(pl.col(name)).otherwise(None).alias(name)
        for name, present in valid.items()
    )


def _checked(
    argument: str, file: str, kind: str, frame: pl.DataFrame, structure: Structure
) -> pl.DataFrame:
    """``frame`` checked to have exactly the columns and dtypes of ``kind``, in file order."""
    found = [(name, _dtype_name(dtype)) for name, dtype in frame.schema.items()]
    _core.check_columns(argument, file, kind, structure._core, found)
    return frame.select(list(_schema(kind, structure)))


def _columns(
    kind: str, frame: pl.DataFrame, structure: Structure
) -> tuple[dict[str, Any], dict[str, NDArray[np.bool_]]]:
    """A checked frame's columns for the Rust checks: numpy arrays (list columns 2-D,
    strings as lists) and, for the columns with nulls, which rows are present (a list row
    holding a null counts as null)."""
    columns: dict[str, Any] = {}
    valid: dict[str, NDArray[np.bool_]] = {}
    for name, dtype in _schema(kind, structure).items():
        s = frame[name]
        if isinstance(dtype, pl.Array):
            if s.null_count() or s.explode().null_count():
                present = s.arr.to_list().list.drop_nulls().list.len().fill_null(0) == dtype.size
                valid[name] = present.to_numpy()
            inner = np.bool_ if dtype.inner == pl.Boolean() else np.float64
            values = np.ascontiguousarray(s.to_numpy(), dtype=inner)
            columns[name] = values.reshape(len(s), dtype.size)
            continue
        if s.null_count():
            valid[name] = s.is_not_null().to_numpy()
            s = s.fill_null({pl.String(): "", pl.Boolean(): False}.get(dtype, 0))
        columns[name] = s.to_list() if dtype == pl.String() else np.ascontiguousarray(s.to_numpy())
    return columns, valid


def _check_destination(path: str | os.PathLike, overwrite: bool) -> None:
    """Fails fast on a destination that cannot be written (see :func:`_write_atomic`)."""
    _core.check_destination("path", os.fspath(path), overwrite)


def _write_atomic(frame: pl.DataFrame, path: str | os.PathLike, text: str, overwrite: bool) -> Path:
    """Writes to a temporary file ``.tensegrity-<pid>-<random>.tmp`` beside ``path``, then
    links it to ``path`` (an error if ``path`` exists, even when another writer made it
    meanwhile) or, with ``overwrite``, renames it over ``path``; the rules are the Rust
    core's (``dataset/files.rs``), shared with ``tensegrity-gen``."""
    path = Path(path)
    _check_destination(path, overwrite)
    tmp = _core.create_temp("path", os.fspath(path))
    try:
        frame.write_parquet(tmp, compression="snappy", metadata={METADATA_KEY: text})
        _core.publish("path", tmp, os.fspath(path), overwrite)
    finally:
        Path(tmp).unlink(missing_ok=True)
    return path


def _read(
    path: str | os.PathLike, kinds: tuple[str, ...], structure: Structure | None
) -> tuple[pl.DataFrame, str, Structure]:
    """Reads a dataset file and checks it (the checks of docs/dataset-schema.md, Reading)
    with the one Rust reader, which turns a damaged file into an error where another
    reader could abort the process. Returns the frame, the metadata text and the structure."""
    if Path(path).is_dir():
        return _read_folder(Path(path), kinds, structure)
    given = None if structure is None else structure_arg(structure)._core
    core, (columns, valid, text) = _core.read_dataset("path", os.fspath(path), list(kinds), given)
    structure = structure if structure is not None else Structure._wrap(core)
    return _frame(_kind(text) or kinds[0], structure, columns, valid), text, structure


def _kind(text: str) -> str | None:
    try:
        kind = json.loads(text).get("kind")
    except (ValueError, AttributeError):
        return None
    return kind if isinstance(kind, str) else None


class _Dataset(Summary):
    """What pools and labels share: a frame of one kind and the metadata that describes it.

    Setting :attr:`frame` checks the new frame against the schema and recomputes the
    metadata's counts and content digest, and :meth:`write` does so again from the current
    frame, so a written file always reads back (or the write fails naming the problem).
    """

    def __init__(self, frame: pl.DataFrame, metadata_text: str, structure: Structure) -> None:
        self.structure = structure
        self._text = metadata_text
        self.frame = frame

    @classmethod
    def _trusted(cls, frame: pl.DataFrame, text: str, structure: Structure) -> Any:
        """An instance from a frame and metadata already checked against each other."""
        out = cls.__new__(cls)
        out.structure, out._frame, out._text, out._meta = structure, frame, text, json.loads(text)
        return out

    @classmethod
    def _from_job(
        cls, made: tuple[dict[str, Any], dict[str, Any], str], structure: Structure
    ) -> Any:
        """An instance from what a Rust job made: its columns and the metadata it sealed
        from them (so the columns need not travel back for their digest)."""
        columns, valid, text = made
        return cls._trusted(_frame(_kind(text) or "", structure, columns, valid), text, structure)

    @property
    def frame(self) -> pl.DataFrame:
        """The table (docs/dataset-schema.md); setting it re-checks it and updates the metadata."""
        return self._frame

    @frame.setter
    def frame(self, frame: pl.DataFrame) -> None:
        self._frame, self._text = self._sealed(frame)
        self._meta = json.loads(self._text)

    @property
    def metadata(self) -> dict[str, Any]:
        """The provenance: structure, sampling, solver settings, counts, content digest."""
        return self._meta

    def __len__(self) -> int:
        return self._frame.height

    def _sealed(self, frame: pl.DataFrame) -> tuple[pl.DataFrame, str]:
        """``frame`` checked against the schema, and the metadata with its content fields
        (counts, digest, schema version) computed from it."""
        kind = _kind(self._text) or ""
        frame = _checked("frame", "", kind, frame, self.structure)
        columns, valid = _columns(kind, frame, self.structure)
        return frame, _core.seal_metadata("frame", self._text, self.structure._core, columns, valid)

    def write(self, path: str | os.PathLike, overwrite: bool = False) -> Path:
        """Writes the data atomically; an existing file is kept unless ``overwrite``.

        The frame is checked against the schema and the metadata's counts and digest are
        recomputed from it first, so an edited frame writes a file that reads back.

        Example:
            >>> import tempfile, pathlib, tensegrity_rs as tr
            >>> pool = tr.generate_pool(tr.six_bar(), 4, progress=False)
            >>> d = pathlib.Path(tempfile.mkdtemp())
            >>> len(tr.Pool.read(pool.write(d / "pool.parquet")))
            4
            >>> pool.frame = pool.frame.head(3)  # counts and digest follow the frame
            >>> tr.Pool.read(pool.write(d / "head.parquet")).counts["samples"]
            3
        """
        frame, text = self._sealed(self._frame)
        return _write_atomic(frame, path, text, overwrite)


@contextmanager
def _progress(desc: str, progress: bool) -> Iterator[Callable[[int, int], None] | None]:
    """A progress bar for a Rust job: the callback it calls with ``(done, total)`` after
    every chunk (None without a bar, so the job never takes the GIL for it)."""
    if not progress:
        yield None
        return
    with tqdm(desc=desc, unit="sample", leave=False) as bar:

        def update(done: int, total: int) -> None:
            bar.total = total
            bar.update(done - bar.n)

        yield update


class Pool(_Dataset):
    """A pool of equilibria: one row per sample, flags kept for every sample.

    ``frame`` has the columns of docs/dataset-schema.md; ``metadata`` is the provenance
    (structure, sampling, solver settings, counts, content digest), its counts and digest
    kept up to date with ``frame``. Samples that did not converge, are unstable or (unless
    the pool was made with ``keep_slack=True``) have a slack cable stay in the pool with
    their flags and are excluded from labelling (see :attr:`usable`, :attr:`slack` and
    :attr:`counts`). The ``slack`` column is per member: filter taut samples with
    ``pool.frame.filter(~pl.col("slack").arr.any())``.

    Example:
        >>> import tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 8, progress=False)
        >>> pool.positions.shape, pool.actuated_rest_lengths.shape, len(pool)
        ((8, 12, 3), (8, 24), 8)
    """

    def _summary(self) -> dict[str, object]:
        c = self.counts
        n = c["samples"]
        return {
            "samples": n,
            "usable": fraction(c["usable"], n),
            "converged": fraction(c["converged"], n),
            "stable": fraction(c["stable"], n),
            "slack": fraction(int(self.slack.any(axis=1).sum()), n),
            "structure": self.structure,
        }

    @property
    def counts(self) -> dict[str, int]:
        """Samples, converged, stable, slack (samples with a slack cable), usable and
        excluded counts (pools before schema version 3 have no ``slack`` count)."""
        return self.metadata["counts"]

    @property
    def sample_id(self) -> NDArray[np.uint64]:
        """(N,) global sample ids."""
        return self.frame["sample_id"].to_numpy()

    @property
    def keep_slack(self) -> bool:
        """Whether samples with a slack cable count as usable (the pool's ``keep_slack``;
        pools before schema version 3 kept them)."""
        return bool(self.metadata.get("keep_slack", True))

    @property
    def slack(self) -> NDArray[np.bool_]:
        """(N, m) per member, a cable shorter than its rest length (rods: False)."""
        width = self.structure.num_members
        return self.frame["slack"].to_numpy().reshape(len(self), width).astype(bool)

    @property
    def usable(self) -> NDArray[np.bool_]:
        """(N,) converged, stable and, unless :attr:`keep_slack`, no slack cable: the
        samples labelling may use."""
        ok = (self.frame["converged"] & self.frame["stable"]).to_numpy()
        return ok if self.keep_slack else ok & ~self.slack.any(axis=1)

    @property
    def positions(self) -> NDArray[np.float64]:
        """(N, n, 3) body-frame positions."""
        return self._array("positions").reshape(len(self), self.structure.num_nodes, 3)

    @property
    def rest_lengths(self) -> NDArray[np.float64]:
        """(N, m) full rest-length vectors in member order."""
        return self._array("rest_lengths")

    @property
    def actuated_rest_lengths(self) -> NDArray[np.float64]:
        """(N, k) rest lengths of the actuated members."""
        return self.rest_lengths[:, self.structure.actuated_indices]

    def _array(self, name: str) -> NDArray[np.float64]:
        width = self.frame.schema[name].size  # type: ignore[attr-defined]
        values = self.frame[name].to_numpy()
        return np.ascontiguousarray(values, dtype=np.float64).reshape(len(self), width)

    @classmethod
    def read(cls, path: str | os.PathLike, structure: Structure | None = None) -> Pool:
        """Reads and validates a pool file: a regular file, its schema version, kind,
        structure, columns (no extra ones, no nulls), counts and content digest.

        ``path`` may also be a dataset folder (:func:`write_folder`): its shards are read
        and checked one by one and joined in shard order, which gives the rows and
        metadata of the unsharded file (plus the ``shards`` list).

        With ``structure=None`` the structure is rebuilt from the file's metadata.
        """
        return cls._trusted(*_read(path, ("pool",), structure))


class Openings(_Dataset):
    """Labelled openings: direct fitting (``kind="openings"``) or inverse (``"inverse"``).

    Direct fitting: ``opening_id, direction, width, fitted, sample_id, label_width``; an
    opening nothing fits has ``fitted=False`` and null label columns. Inverse: ``sample_id,
    direction, width, method``, one row per usable pool configuration. ``metadata`` names
    the pool the labels were made from (its content digest); its own counts and digest are
    kept up to date with ``frame``.

    Example:
        >>> import tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 16, progress=False)
        >>> inv = tr.inverse_openings(pool, progress=False)
        >>> inv.kind, inv.directions.shape == (pool.counts["usable"], 3)
        ('inverse', True)
    """

    @property
    def kind(self) -> str:
        """``openings`` (direct fitting) or ``inverse``."""
        return self.metadata["kind"]

    @property
    def counts(self) -> dict[str, int]:
        """Openings, fitted and unfitted counts."""
        return self.metadata["counts"]

    def _summary(self) -> dict[str, object]:
        head: dict[str, object] = {"kind": repr(self.kind), "openings": len(self)}
        if self.kind == "openings":
            head["fitted"] = fraction(self.counts["fitted"], len(self))
        return head | {"widths": span(self.widths)}

    @property
    def directions(self) -> NDArray[np.float64]:
        """(K, 3) unit normals."""
        return np.ascontiguousarray(self.frame["direction"].to_numpy(), dtype=np.float64)

    @property
    def widths(self) -> NDArray[np.float64]:
        """(K,) gaps h."""
        return self.frame["width"].to_numpy()

    @classmethod
    def read(
        cls,
        path: str | os.PathLike,
        structure: Structure | None = None,
        pool: Pool | None = None,
    ) -> Openings:
        """Reads and validates a labels file or dataset folder (the checks of
        :meth:`Pool.read`); with ``pool``, checks it was made from that pool (by its
        content digest)."""
        if pool is not None:
            structure = pool.structure if structure is None else structure
        out = cls._trusted(*_read(path, ("openings", "inverse"), structure))
        if pool is not None:
            _core.check_pool_identity("pool", out._text, pool._text)
        return out


def generate_pool(
    structure: Structure,
    count: int = 50_000,
    *,
    spread: float = 0.05,
    seed: int = 0,
    shard: str | None = None,
    threads: int | None = None,
    tol: float = DEFAULTS["solver"]["tol"],
    max_iter: int = DEFAULTS["solver"]["max_iter"],
    keep_slack: bool = False,
    progress: bool = True,
) -> Pool:
    """A pool of ``count`` equilibria from random actuated rest lengths.

    Actuated rest lengths are uniform in ``nominal +/- spread`` (the paper's authors used
    +/- 0.05 around 0.25), the others stay nominal; each sample is solved from the nominal
    configuration and stored in the body frame with its converged/stable flags, iteration
    count, residual, energy and per-member ``slack`` flags (cables shorter than their rest
    length). Samples with a slack cable are not :attr:`Pool.usable` unless ``keep_slack``
    (recorded in the metadata). ``shard="I/N"`` makes only shard I (0-based) of the job:
    shards together equal the unsharded pool. Solving runs in chunks with a progress bar.
    Integers are ints or numpy integers (docs/design.md): ``count >= 1``, ``seed`` in
    ``[0, 2**64 - 1]``, ``max_iter`` in ``[1, 2**32 - 1]``, ``threads`` None or in
    ``[1, 1024]`` (the core checks the ranges); anything else raises
    :class:`TensegrityInputError` naming it.

    Example:
        >>> import tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 10, seed=3, progress=False)
        >>> pool.counts["samples"], pool.metadata["sampling"]["seed"]
        (10, 3)
    """
    count, seed = integer(count, "count", 1), integer(seed, "seed", 0, SEED_MAX)
    max_iter, threads = integer(max_iter, "max_iter"), _threads(threads)
    with _progress("pool", progress) as report:
        made = _core.pool_job(
            structure_arg(structure)._core,
            count,
            real(spread, "spread"),
            seed,
            shard,
            real(tol, "tol"),
            max_iter,
            threads,
            flag(keep_slack, "keep_slack"),
            report,
        )
    return Pool._from_job(made, structure)


def label_openings(
    pool: Pool,
    count: int = 50_000,
    *,
    seed: int = 0,
    distribution: Literal["tight", "authors"] = "tight",
    width_range: tuple[float, float] | None = None,
    max_draws: int | None = None,
    criterion: Literal["rest_lengths", "shape"] = "rest_lengths",
    clearance: float = 0.0,
    shard: str | None = None,
    directions: ArrayLike | None = None,
    widths: ArrayLike | None = None,
    threads: int | None = None,
    progress: bool = True,
) -> Openings:
    """Direct fitting (eq. 10): openings labelled with the best usable pool configuration.

    Directions are uniform on the sphere. With ``distribution="tight"`` each width h is
    uniform between the narrowest width any usable pool configuration reaches along the
    direction and the nominal configuration's width along it, so the narrowest openings
    are just passable and the widest are passable undeformed. ``"authors"`` is the paper's
    authors' distribution (their MATLAB code): h uniform in ``width_range`` (default
    ``(0.05, 1.05)``, the six-bar's units, rods 0.5), and only openings some usable
    configuration fits at the labelling limit are kept, so every opening is fitted and
    ``count`` counts kept openings; sampling draws candidates until ``count`` fit and fails
    after ``max_draws`` candidates (default ``max(10_000, 100 * count)``), or at once when
    none of the first 10,000 fits. (The authors normalise a Gaussian vector; that is the
    same uniform distribution on the sphere as ours.) The label is the configuration that
    fits ``width <= (1 - clearance) h`` and is best by ``criterion``: ``"rest_lengths"``
    (actuated rest lengths closest to nominal, as in the authors' code) or ``"shape"``
    (body-frame positions closest to the nominal shape, as in the paper's text). Tight
    openings nothing fits are kept with ``fitted=False``. Pass ``directions`` (K, 3) and
    ``widths`` (K,) to label given openings instead of sampled ones (no ``shard``: they are
    one job). Sampling and labelling run as one Rust job, in chunks, with a progress bar.

    Example:
        >>> import tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 32, progress=False)
        >>> labels = tr.label_openings(pool, 16, seed=1, progress=False)
        >>> bool((labels.frame["label_width"] <= labels.frame["width"]).all())
        True
        >>> wide = tr.label_openings(pool, 16, distribution="authors", progress=False)
        >>> wide.counts["fitted"], wide.metadata["sampling"]["width_range"]
        (16, [0.05, 1.05])
    """
    if width_range is not None:
        width_range = pair(width_range, "width_range")
    if max_draws is not None:
        max_draws = integer(max_draws, "max_draws", 1, SEED_MAX)
    seed, threads = integer(seed, "seed", 0, SEED_MAX), _threads(threads)
    dirs = None if directions is None else floats(directions, "directions")
    h = None if widths is None else floats(widths, "widths")
    if dirs is not None and h is not None:
        if dirs.ndim != 2 or dirs.shape[1] != 3 or h.shape != (dirs.shape[0],):
            raise _Error(
                f"widths: directions must be (K, 3) and widths (K,), got {dirs.shape} and {h.shape}"
            )
        count = dirs.shape[0]
    else:
        count = integer(count, "count", 1)
    columns, valid = _columns("pool", pool.frame, pool.structure)
    with _progress("openings", progress) as report:
        made = _core.openings_job(
            pool.structure._core,
            columns,
            valid,
            pool._text,
            count,
            seed,
            str(distribution),
            width_range,
            max_draws,
            str(criterion),
            real(clearance, "clearance"),
            shard,
            dirs,
            h,
            threads,
            report,
        )
    return Openings._from_job(made, pool.structure)


def inverse_openings(
    pool: Pool,
    method: Literal["svd", "exact"] = "svd",
    *,
    threads: int | None = None,
    progress: bool = True,
) -> Openings:
    """Inverse fitting (eq. 11): each usable pool configuration with its tightest opening.

    ``method="svd"`` takes the direction of least spread of the centred nodes;
    ``"exact"`` the exact minimum-width direction of the convex hull.

    Example:
        >>> import tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 8, progress=False)
        >>> svd = tr.inverse_openings(pool, progress=False).widths
        >>> exact = tr.inverse_openings(pool, "exact", progress=False).widths
        >>> bool((exact <= svd + 1e-12).all())
        True
    """
    threads = _threads(threads)
    columns, valid = _columns("pool", pool.frame, pool.structure)
    with _progress(f"inverse ({method})", progress) as report:
        made = _core.inverse_job(
            pool.structure._core, columns, valid, pool._text, str(method), threads, report
        )
    return Openings._from_job(made, pool.structure)


def training_arrays(openings: Openings, pool: Pool) -> dict[str, NDArray]:
    """Arrays for learning opening -> configuration, fitted openings only.

    Returns ``directions`` (K, 3), ``widths`` (K,), ``rest_lengths`` (K, k) the label's
    ACTUATED rest lengths, ``positions`` (K, n, 3) the label's body-frame positions and
    ``sample_id`` (K,). For inverse openings every row is its own label. The labels must
    have been made from ``pool`` (checked by content digest).

    Example:
        >>> import tensegrity_rs as tr
        >>> pool = tr.generate_pool(tr.six_bar(), 16, progress=False)
        >>> a = tr.training_arrays(tr.inverse_openings(pool, progress=False), pool)
        >>> sorted(a)
        ['directions', 'positions', 'rest_lengths', 'sample_id', 'widths']
    """
    _core.check_pool_identity("pool", openings._text, pool._text)
    frame = openings.frame
    if openings.kind == "openings":
        frame = frame.filter(pl.col("fitted"))
    label = frame["sample_id"].to_numpy().astype(np.uint64)
    ids = pool.sample_id
    order = np.argsort(ids, kind="stable")
    pos = np.searchsorted(ids[order], label)
    rows = order[np.minimum(pos, len(ids) - 1)]
    if label.size and not (ids[rows] == label).all():
        raise _Error("pool: the labels name sample ids that are not in this pool")
    return {
        "directions": np.ascontiguousarray(frame["direction"].to_numpy(), dtype=np.float64),
        "widths": frame["width"].to_numpy(),
        "rest_lengths": pool.actuated_rest_lengths[rows],
        "positions": pool.positions[rows],
        "sample_id": label,
    }


# Dataset folders ------------------------------------------------------------------------
MANIFEST = "manifest.json"
"""The file of a dataset folder that lists its shards; written last, so a folder without
it is never taken for a dataset."""
FOLDER_FORMAT = "tensegrity_rs.dataset-folder"
# What differs between the shards of one job: the rest of the metadata is the job.
_SHARD_SAMPLING = ("shard", "start", "stop", "candidate_start", "candidate_stop", "drawn")
_SHARD_FIELDS = ("counts", "digest", "shards")


def shard_file(index: int, count: int) -> str:
    """The file name of shard ``index`` of ``count`` in a dataset folder.

    Example:
        >>> shard_file(2, 16)
        'shard-00002-of-00016.parquet'
    """
    return f"shard-{index:05d}-of-{count:05d}.parquet"


def job_identity(dataset: _Dataset) -> dict[str, Any]:
    """What a shard's metadata says about its job: everything but the shard's own range,
    counts and digest, with the structure by its digest. All shards of a job agree on it.

    Example:
        >>> import tensegrity_rs as tr
        >>> a = tr.generate_pool(tr.six_bar(), 8, shard="0/2", progress=False)
        >>> b = tr.generate_pool(tr.six_bar(), 8, shard="1/2", progress=False)
        >>> job_identity(a) == job_identity(b), b.metadata["sampling"]["start"]
        (True, 4)
    """
    return _identity(dataset.metadata, dataset.structure)


def _identity(metadata: dict[str, Any], structure: Structure) -> dict[str, Any]:
    job = {k: v for k, v in metadata.items() if k not in _SHARD_FIELDS}
    job["sampling"] = {k: v for k, v in job["sampling"].items() if k not in _SHARD_SAMPLING}
    job["structure"] = structure.digest
    return job


def _job_id(job: dict[str, Any]) -> str:
    text = json.dumps(job, sort_keys=True, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return "sha256:" + h.hexdigest()


def local_shards(
    job: Callable[..., Any],
    source: Any,
    count: int,
    *,
    shards: int,
    threads: int | None = None,
    **kwargs: Any,
) -> Iterator[tuple[int, Any]]:
    """The ``shards`` shards of a dataset job, one after another in this process: ``(I,
    job(source, count, shard="I/N", threads=threads, progress=False, **kwargs))``, the
    in-process twin of :func:`tensegrity_rs.cluster.map_shards`, for :func:`write_folder`.

    Example:
        >>> import tensegrity_rs as tr
        >>> [(i, len(p)) for i, p in local_shards(tr.generate_pool, tr.six_bar(), 5, shards=2)]
        [(0, 2), (1, 3)]
    """
    extra = dict(kwargs, threads=threads, progress=False)
    for i in range(shards):
        yield i, job(source, count, shard=f"{i}/{shards}", **extra)


def write_folder(
    path: str | os.PathLike,
    shards: int,
    parts: Iterable[tuple[int, _Dataset]],
    *,
    overwrite: bool = False,
    progress: bool = True,
) -> Path:
    """Writes the ``shards`` shards of one job as a dataset folder: one Parquet file per
    shard (each a complete dataset file, readable alone) and ``manifest.json`` (the job,
    its id, every shard's row count, content digest and file SHA-256).

    ``parts`` yields ``(index, dataset)`` in any order (as a cluster finishes them). The
    folder is filled under a temporary sibling name and renamed into place only when every
    shard is there and the manifest is written, so an interrupted job leaves no folder
    that looks complete (and removes its temporary one). An existing ``path`` is an error
    unless ``overwrite``, and then only a dataset folder (one with a manifest) is replaced.

    Example:
        >>> import tempfile, pathlib, tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> parts = ((i, tr.generate_pool(s, 10, shard=f"{i}/3", progress=False))
        ...          for i in range(3))
        >>> out = write_folder(pathlib.Path(tempfile.mkdtemp()) / "pool", 3, parts,
        ...                    progress=False)
        >>> sorted(p.name for p in out.iterdir())[:2], len(tr.Pool.read(out))
        (['manifest.json', 'shard-00000-of-00003.parquet'], 10)
    """
    shards = integer(shards, "shards", 1)
    path = Path(path)
    _check_folder_destination(path, overwrite)
    tmp = path.with_name(f".{path.name}.tensegrity-{os.getpid()}-{secrets.token_hex(8)}.tmp")
    tmp.mkdir()
    try:
        entries: dict[int, dict[str, Any]] = {}
        job = None
        with tqdm(total=shards, desc="shards", unit="shard", disable=not progress) as bar:
            for index, part in parts:
                spec = f"{index}/{shards}"
                got = part.metadata["sampling"].get("shard")
                if got != spec:
                    raise _Error(f"shards: part {index} is shard {got!r}, expected {spec!r}")
                if index in entries:
                    raise _Error(f"shards: shard {spec} was given twice")
                this = job_identity(part)
                if job is not None and this != job:
                    raise _Error(f"shards: shard {spec} belongs to another job than shard 0's")
                job = this
                name = shard_file(index, shards)
                part.write(tmp / name)
                entries[index] = {
                    "index": index,
                    "shard": spec,
                    "file": name,
                    "rows": len(part),
                    "digest": part.metadata["digest"],
                    "sha256": _file_digest(tmp / name),
                }
                bar.update()
        missing = sorted(set(range(shards)) - set(entries))
        if missing:
            raise _Error(f"shards: the job ended without shard(s) {missing} of {shards}")
        assert job is not None  # shards >= 1 and none missing
        manifest = {
            "format": FOLDER_FORMAT,
            "version": 1,
            "kind": job["kind"],
            "job_id": _job_id(job),
            "job": job,
            "shards": [entries[i] for i in range(shards)],
        }
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
        _publish_folder(tmp, path, overwrite)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def _check_folder_destination(path: Path, overwrite: bool) -> None:
    """A dataset folder may be made where nothing is, or (with ``overwrite``) replace a
    dataset folder; its parent directory must exist."""
    if not path.parent.is_dir():
        raise _Error(f"path: the directory {path.parent} does not exist")
    if path.exists() or path.is_symlink():
        if not overwrite:
            raise _Error(f"path: {path} exists; pass --force (overwrite=True) to replace it")
        if not (path.is_dir() and (path / MANIFEST).is_file()):
            raise _Error(f"path: {path} exists and is not a dataset folder; not replacing it")


def _publish_folder(tmp: Path, path: Path, overwrite: bool) -> None:
    """Moves the complete folder ``tmp`` to ``path`` (renames are atomic on one file
    system); an old dataset folder is moved aside first and removed after."""
    _check_folder_destination(path, overwrite)  # again: another writer may have finished
    old = None
    if path.exists():
        old = tmp.with_name(tmp.name + ".old")
        path.rename(old)
    try:
        tmp.rename(path)
    except OSError:
        if old is not None:
            old.rename(path)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


_FOLDER_KINDS = ("pool", "openings", "inverse")


def _manifest(
    path: Path, kinds: tuple[str, ...] = _FOLDER_KINDS
) -> tuple[dict[str, Any], list[Path]]:
    """A dataset folder's manifest checked against the folder: its ``format``, ``version``
    (1) and ``kind`` (one of ``kinds``, what the reader expects); its ``job`` hashing to its
    ``job_id``; shards ``0..N-1`` listed once each, with int indices, as the plain file names
    :func:`shard_file` gives inside the folder, every file there with its SHA-256; and
    nothing else in the folder (no other file or directory of any name). Returns the
    manifest and the shard files in shard order."""
    where = path / MANIFEST
    fail = lambda problem: _Error(f"path: {path}: {problem}")  # noqa: E731
    if not where.is_file():
        raise fail(
            f"is not a regular file, and a directory without {MANIFEST}: not a dataset folder "
            "(or an unfinished one)"
        )
    try:
        manifest = json.loads(where.read_text())
    except (ValueError, UnicodeDecodeError) as e:
        raise fail(f"{MANIFEST} is not a dataset folder manifest ({e!r})") from None
    if not isinstance(manifest, dict):
        raise fail(f"{MANIFEST} is not a dataset folder manifest (not a JSON object)")
    if manifest.get("format") != FOLDER_FORMAT:
        raise fail(f"{MANIFEST} has format {manifest.get('format')!r}, not {FOLDER_FORMAT!r}")
    version = manifest.get("version")
    if type(version) is not int or version != 1:
        raise fail(f"{MANIFEST}: version is {version!r}; this reader reads version 1")
    kind = manifest.get("kind")
    if not isinstance(kind, str) or kind not in kinds:
        raise fail(f"{MANIFEST}: kind is {kind!r}, expected one of {list(kinds)}")
    job, job_id = manifest.get("job"), manifest.get("job_id")
    if not isinstance(job, dict) or not isinstance(job_id, str):
        raise fail(f"{MANIFEST}: job must be an object and job_id a string")
    if _job_id(job) != job_id:
        raise fail(f"{MANIFEST}: job does not hash to job_id {job_id!r} (the job was edited)")
    if job.get("kind") != kind:
        raise fail(f"{MANIFEST}: kind is {kind!r} but the job's kind is {job.get('kind')!r}")
    entries = manifest.get("shards")
    if not isinstance(entries, list) or not entries:
        raise fail(f"{MANIFEST}: shards must be a non-empty list")
    count = len(entries)
    for k, e in enumerate(entries):
        at = f"{MANIFEST}: shards[{k}]"
        if not isinstance(e, dict):
            raise fail(f"{at} is not an object")
        for field in ("index", "rows"):
            if type(e.get(field)) is not int:  # not bool, not "0"
                raise fail(f"{at}.{field} is {e.get(field)!r}, not an int")
        for field in ("digest", "sha256", "shard"):
            if not isinstance(e.get(field), str):
                raise fail(f"{at}.{field} is {e.get(field)!r}, not a string")
    indices = [e["index"] for e in entries]
    doubled = sorted({i for i in indices if indices.count(i) > 1})
    missing = sorted(set(range(count)) - set(indices))
    if doubled or missing:
        raise fail(f"{MANIFEST} lists shard(s) {doubled} twice and misses {missing}")
    entries = sorted(entries, key=lambda e: e["index"])
    for e in entries:
        at = f"{MANIFEST}: shard {e['index']}"
        name = shard_file(e["index"], count)
        if e.get("file") != name:  # a plain name in the folder: no "../x", no absolute path
            raise fail(f"{at} has file {e.get('file')!r}, expected {name!r}")
        if e["shard"] != f"{e['index']}/{count}":
            raise fail(f"{at} has shard {e['shard']!r}, expected '{e['index']}/{count}'")
    files = [path / e["file"] for e in entries]
    # Only what write_folder puts there: any other entry (a foreign shard of any spelling,
    # a subdirectory, a stray file) means the folder is not the job's as written.
    listed = {MANIFEST, *(f.name for f in files)}
    foreign = sorted(p.name for p in path.iterdir() if p.name not in listed)
    if foreign:
        raise fail(
            f"holds file(s) or directories the manifest does not list (foreign shards): {foreign}"
        )
    for entry, file in zip(entries, files):
        if not file.is_file():
            raise fail(f"shard {entry['index']} ({file.name}) is missing")
        if _file_digest(file) != entry["sha256"]:
            raise fail(
                f"shard {entry['index']} ({file.name}) is not the file the job wrote "
                "(its SHA-256 differs from the manifest's): damaged, or a shard of another job"
            )
    manifest["shards"] = entries
    return manifest, files


def _read_folder(
    path: Path, kinds: tuple[str, ...], structure: Structure | None
) -> tuple[pl.DataFrame, str, Structure]:
    """Reads a dataset folder (:func:`write_folder`): the manifest's checks, then every
    shard through the one reader, each checked to be shard ``i/N`` of the manifest's job.
    The rows are joined in shard order and the metadata is the unsharded job's: its
    sampling range the whole job, counts and digest of all rows, plus ``shards``."""
    manifest, files = _manifest(path, kinds)
    frames, metas = [], []
    for index, file in enumerate(files):
        frame, text, structure = _read(file, kinds, structure)
        meta = json.loads(text)
        spec = f"{index}/{len(files)}"
        if meta["sampling"].get("shard") != spec:
            raise _Error(
                f"path: {file}: is shard {meta['sampling'].get('shard')!r}, the manifest "
                f"lists it as {spec!r}"
            )
        # The job id covers the kind too (checked against the manifest's by _manifest).
        if _job_id(_identity(meta, structure)) != manifest["job_id"]:
            raise _Error(f"path: {file}: is a shard of another job than the manifest's")
        entry = manifest["shards"][index]
        if len(frame) != entry["rows"]:
            raise _Error(
                f"path: {file}: has {len(frame)} rows, the manifest's shard {index} "
                f"rows is {entry['rows']}"
            )
        if meta.get("digest") != entry["digest"]:
            raise _Error(
                f"path: {file}: digest is {meta.get('digest')!r}, the manifest's shard "
                f"{index} digest is {entry['digest']!r}"
            )
        frames.append(frame)
        metas.append(meta)
    assert structure is not None  # a manifest lists at least one shard
    merged = dict(metas[0])
    sampling = dict(merged["sampling"])
    sampling.update(shard=None, start=0, stop=sampling["count"])
    if "candidate_start" in sampling:  # authors' openings: the shards' candidate ranges tile
        sampling["candidate_start"] = metas[0]["sampling"]["candidate_start"]
        sampling["candidate_stop"] = metas[-1]["sampling"]["candidate_stop"]
        sampling["drawn"] = sampling["candidate_stop"] - sampling["candidate_start"]
    merged["sampling"] = sampling
    merged["shards"] = [
        {"shard": e["shard"], "file": e["file"], "digest": e["digest"]} for e in manifest["shards"]
    ]
    frame = pl.concat(frames)
    kind = merged["kind"]
    columns, valid = _columns(kind, frame, structure)
    text = _core.seal_metadata("path", json.dumps(merged), structure._core, columns, valid)
    return frame, text, structure


def scan(path: str | os.PathLike) -> pl.LazyFrame:
    """A lazy polars frame over a dataset folder's shards in shard order, for data larger
    than memory. The manifest is checked first (as :meth:`Pool.read` does: format, version,
    kind, job against job_id, shards ``0..N-1`` once each by their plain file names, nothing
    else in the folder) and every shard file's SHA-256 against it, so polars reads exactly
    the bytes the job wrote; the rows' own checks are :meth:`Pool.read`'s.

    Example:
        >>> import tempfile, pathlib, tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> parts = ((i, tr.generate_pool(s, 6, shard=f"{i}/2", progress=False))
        ...          for i in range(2))
        >>> out = write_folder(pathlib.Path(tempfile.mkdtemp()) / "p", 2, parts, progress=False)
        >>> scan(out).select("sample_id").collect()["sample_id"].to_list()
        [0, 1, 2, 3, 4, 5]
    """
    path = Path(path)
    if not path.is_dir():
        raise _Error(f"path: {path} is not a dataset folder")
    _, files = _manifest(path)
    return pl.scan_parquet(files)
