"""The tensegrity model: nodes, rods, cables, and the paper's matrices (eq. 1, 4-6)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from tensegrity_rs import _core
from tensegrity_rs._checks import flags, floats, indices, integer, pair, real, structure_arg

CableLaw = Literal["linear", "tension_only"]
"""How cables act below their rest length: ``linear`` (they push, the default) or
``tension_only`` (force ``mu max(0, l - rho)``: they go slack); docs/cables.md."""


class Structure:
    """An immutable tensegrity: members, stiffness, rest lengths, actuated set, nominal shape.

    Build one from arrays, from a structure file (:meth:`from_file`, written by
    :meth:`write`; the format is docs/structure-file.md), from the authors' MATLAB robot
    files (:meth:`from_matlab`), or use the presets :func:`six_bar` and :func:`prism`;
    :func:`load_structure` takes any of them by name. The nominal equilibrium is solved
    once, from ``initial_guess``, when the structure is made; :meth:`from_nominal` rebuilds
    a structure from stored arrays without solving.

    Two structures are equal (``==``, :meth:`difference`) when their model data are the
    same exactly and their nominal positions agree within 1e-9 in every coordinate; equal
    structures hash alike (:attr:`digest`).

    ``cable_law`` is the cables' force law (:data:`CableLaw`): ``"linear"`` (the default:
    every member a bilateral spring, so a cable shorter than its rest length pushes) or
    ``"tension_only"`` (a cable carries ``mu max(0, l - rho)`` and goes slack), see
    docs/cables.md. The nominal equilibrium is solved under the linear law and then
    verified under the chosen one, so it is the same shape whenever its cables are taut.

    Validity rules travel with the model: ``rod_radius`` (rods are bars; two rods closer
    than twice it collide; 0 = no clearance rule; default 1/80 of the shortest rod rest
    length, a 1:40 diameter-to-length ratio of SUPERball-like struts, reduced if needed
    so the nominal rods keep 10% of their distance free) and ``actuator_limits``
    ``(low, high)`` of every actuated rest length (default the pool generator's range:
    smallest actuated nominal minus 40% of it to the largest plus the same; six-bar
    (0.15, 0.35)). Certified morphing, inverse kinematics and the course obey them. See
    docs/physics.md.

    Example:
        >>> import numpy as np, tensegrity_rs as tr
        >>> s = tr.six_bar()
        >>> s.num_nodes, s.members.shape, int(s.actuated.sum())
        (12, (30, 2), 24)
    """

    def __init__(
        self,
        members: ArrayLike,
        is_rod: ArrayLike,
        stiffness: ArrayLike,
        rest_lengths: ArrayLike,
        initial_guess: ArrayLike,
        actuated: ArrayLike | None = None,
        cable_law: CableLaw = "linear",
        *,
        rod_radius: float | None = None,
        actuator_limits: tuple[float, float] | None = None,
    ) -> None:
        model = _model_arrays(members, is_rod, stiffness, rest_lengths, actuated)
        rules = _rules(rod_radius, actuator_limits)
        core = _core.Structure(*model, _matrix(initial_guess, "initial_guess"), *rules)
        self._core = _with_law(core, cable_law)

    @classmethod
    def from_nominal(
        cls,
        members: ArrayLike,
        is_rod: ArrayLike,
        stiffness: ArrayLike,
        rest_lengths: ArrayLike,
        nominal_positions: ArrayLike,
        actuated: ArrayLike | None = None,
        cable_law: CableLaw = "linear",
        *,
        rod_radius: float | None = None,
        actuator_limits: tuple[float, float] | None = None,
    ) -> Structure:
        """A structure from stored arrays, its ``nominal_positions`` (n, 3) kept bit for bit.

        Nothing is solved: the positions must be centred, in balance at the nominal rest
        lengths (net node force at most 1e-8) and stable (under ``cable_law`` too), or
        TensegrityInputError names ``nominal_positions`` (``cable_law``).

        Example:
            >>> s = six_bar()
            >>> back = Structure.from_nominal(s.members, s.is_rod, s.stiffness,
            ...                               s.rest_lengths, s.nominal_positions, s.actuated)
            >>> back == s, bool((back.nominal_positions == s.nominal_positions).all())
            (True, True)
        """
        model = _model_arrays(members, is_rod, stiffness, rest_lengths, actuated)
        nominal = _matrix(nominal_positions, "nominal_positions")
        core = _core.Structure.from_nominal(*model, nominal)
        core = core.with_rules(*_rules(rod_radius, actuator_limits))
        return cls._wrap(_with_law(core, cable_law))

    @classmethod
    def from_file(cls, path: str | os.PathLike[str]) -> Structure:
        """A structure from a structure file (JSON; docs/structure-file.md).

        A file with ``initial_guess`` is solved from it; one with ``nominal_positions`` (as
        :meth:`write` makes) is verified and kept bit for bit. Errors name the file and the
        field (TensegrityInputError).

        Example:
            >>> import tempfile, pathlib
            >>> path = pathlib.Path(tempfile.mkdtemp()) / "robot.json"
            >>> Structure.from_file(six_bar().write(path)) == six_bar()
            True
        """
        return cls._wrap(_core.read_structure_file(os.fspath(path)))

    def write(self, path: str | os.PathLike[str], overwrite: bool = False) -> Path:
        """Writes this structure as a structure file (atomically; an existing file only with
        ``overwrite``) and returns its path. Reading it back gives an equal structure with
        the same nominal positions, bit for bit.

        Example:
            >>> import tempfile, pathlib
            >>> path = prism(4).write(pathlib.Path(tempfile.mkdtemp()) / "prism4.json")
            >>> path.read_text().splitlines()[1]
            '  "format": "tensegrity_rs.structure",'
        """
        _core.write_structure_file(self._core, os.fspath(path), overwrite)
        return Path(path)

    @classmethod
    def from_matlab(cls, path: str | os.PathLike[str]) -> Structure:
        """A structure from the paper's authors' MATLAB robot file (``data_robot_*.mat``).

        The file holds node-by-node matrices ``Cables`` and ``Rods`` (nonzero where a
        member joins nodes i and j, either triangle or both), ``rest_lengths`` and
        ``stiffness_coef`` (the member's value at (i, j) or (j, i)), and ``nodes_position``
        (the initial guess, 3 x n or n x 3). Members come in the authors' order: cables
        with i ascending then j > i, then rods in the same order; every cable is actuated
        (their datasets vary all cables). Needs scipy (``pip install
        tensegrity_rs[matlab]``).

        Example:
            >>> import tempfile, pathlib, scipy.io
            >>> s = six_bar()
            >>> n = s.num_nodes
            >>> mats = {k: np.zeros((n, n)) for k in ("Cables", "Rods", "rest_lengths",
            ...                                       "stiffness_coef")}
            >>> for (i, j), rod, mu, rho in zip(s.members, s.is_rod, s.stiffness,
            ...                                 s.rest_lengths):
            ...     mats["Rods" if rod else "Cables"][i, j] = 1
            ...     mats["stiffness_coef"][i, j], mats["rest_lengths"][i, j] = mu, rho
            >>> path = pathlib.Path(tempfile.mkdtemp()) / "data_robot_sixbar.mat"
            >>> scipy.io.savemat(path, dict(mats, nodes_position=s.nominal_positions.T))
            >>> Structure.from_matlab(path) == s
            True
        """
        from tensegrity_rs._matlab import FILE_FIELDS, robot_arrays

        arrays = robot_arrays(path)
        try:
            return cls(**arrays)
        except _core.TensegrityInputError as e:
            argument, _, problem = str(e).partition(": ")
            field = FILE_FIELDS.get(argument, argument)
            raise _core.TensegrityInputError(f"{os.fspath(path)}: {field}: {problem}") from None

    @classmethod
    def _wrap(cls, core: _core.Structure) -> Structure:
        obj = cls.__new__(cls)
        obj._core = core
        return obj

    # Identity ---------------------------------------------------------------------------
    def difference(self, other: Structure) -> str | None:
        """The first part in which ``other`` is another structure, or None when it is the same.

        The parts: ``num_nodes``, ``members``, ``is_rod``, ``stiffness``, ``rest_lengths``,
        ``actuated``, ``cable_law`` (compared exactly), ``nominal_positions`` (within
        1e-9: they are solved, and solves on other CPUs may differ in the last bits), then
        the rules ``rod_radius`` and ``actuator_limits`` (exactly).

        Example:
            >>> six_bar().difference(six_bar().with_actuated(np.arange(30) < 12))
            'actuated'
        """
        return self._core.difference(structure_arg(other, "other")._core)

    @property
    def digest(self) -> str:
        """``sha256:<hex>`` of the exact model data; nominal positions are left out.

        Example:
            >>> six_bar().digest == six_bar().digest, len(six_bar().digest)
            (True, 71)
        """
        return self._core.digest

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Structure):
            return NotImplemented
        return self.difference(other) is None

    def __hash__(self) -> int:
        return hash(self.digest)

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        """Pickled as its model arrays and nominal positions, read back bit for bit
        (:meth:`from_nominal`), so a structure travels to other processes (Ray tasks).

        Example:
            >>> import pickle
            >>> s = six_bar(); back = pickle.loads(pickle.dumps(s))
            >>> back == s, bool((back.nominal_positions == s.nominal_positions).all())
            (True, True)
        """
        arrays = (self.members, self.is_rod, self.stiffness, self.rest_lengths)
        nominal = (self.nominal_positions, self.actuated, self.cable_law)
        return _unpickle, (*arrays, *nominal, self.rod_radius, self.actuator_limits)

    # Properties -------------------------------------------------------------------------
    @property
    def num_nodes(self) -> int:
        """Number of nodes n."""
        return self._core.num_nodes

    @property
    def num_members(self) -> int:
        """Number of members m (cables and rods)."""
        return self._core.num_members

    @property
    def members(self) -> NDArray[np.int64]:
        """(m, 2) node pairs, in member order."""
        return self._core.members

    @property
    def is_rod(self) -> NDArray[np.bool_]:
        """(m,) True for rods, False for cables."""
        return self._core.is_rod

    @property
    def stiffness(self) -> NDArray[np.float64]:
        """(m,) member stiffness mu."""
        return self._core.stiffness

    @property
    def rest_lengths(self) -> NDArray[np.float64]:
        """(m,) nominal rest lengths rho."""
        return self._core.rest_lengths

    @property
    def actuated(self) -> NDArray[np.bool_]:
        """(m,) True for actuated members."""
        return self._core.actuated

    @property
    def actuated_indices(self) -> NDArray[np.int64]:
        """Indices of the actuated members, in member order."""
        return np.flatnonzero(self.actuated)

    @property
    def nominal_positions(self) -> NDArray[np.float64]:
        """(n, 3) equilibrium at the nominal rest lengths, centroid at the origin."""
        return self._core.nominal_positions

    @property
    def cable_law(self) -> CableLaw:
        """The cables' force law, ``"linear"`` or ``"tension_only"`` (docs/cables.md)."""
        return self._core.cable_law

    def with_cable_law(self, cable_law: CableLaw) -> Structure:
        """The same structure under another cable law, its nominal positions kept bit for
        bit and verified under the new law (refused, naming ``cable_law``, when a nominal
        cable would push: then it is no equilibrium of the tension-only law).

        Example:
            >>> s = six_bar().with_cable_law("tension_only")
            >>> s.cable_law, s == six_bar(), s.difference(six_bar())
            ('tension_only', False, 'cable_law')
        """
        return Structure._wrap(_with_law(self._core, cable_law))

    @property
    def rod_radius(self) -> float:
        """Radius of every rod: no two rods may come closer than twice it (0: no rule)."""
        return self._core.rod_radius

    @property
    def actuator_limits(self) -> tuple[float, float]:
        """``(low, high)`` range of every actuated rest length (the actuators' reach)."""
        return self._core.actuator_limits

    def with_rules(
        self,
        rod_radius: float | None = None,
        actuator_limits: tuple[float, float] | None = None,
    ) -> Structure:
        """The same structure with other validity rules (None keeps the current one).

        A negative radius, one that the nominal rods do not clear, or limits that exclude
        an actuated nominal rest length raise TensegrityInputError naming the argument.

        Example:
            >>> s = six_bar().with_rules(rod_radius=0.01, actuator_limits=(0.2, 0.3))
            >>> s.rod_radius, s.actuator_limits, s == six_bar(), s.difference(six_bar())
            (0.01, (0.2, 0.3), False, 'rod_radius')
        """
        return Structure._wrap(self._core.with_rules(*_rules(rod_radius, actuator_limits)))

    def with_actuated(self, actuated: ArrayLike) -> Structure:
        """The same structure with another actuated set: an (m,) bool mask. Default actuator
        limits follow the new set; limits set with :meth:`with_rules` are kept (and refused,
        naming ``actuator_limits``, when they exclude a nominal rest length of the new set).

        Example:
            >>> s = six_bar().with_actuated(np.arange(30) < 12)
            >>> int(s.actuated.sum())
            12
        """
        return Structure._wrap(self._core.with_actuated(_vector(actuated, bool, "actuated")))

    def full_rest_lengths(self, actuated_rest_lengths: ArrayLike) -> NDArray[np.float64]:
        """Full (..., m) rest lengths from (..., k) actuated ones, the rest held nominal.

        Example:
            >>> s = six_bar()
            >>> s.full_rest_lengths(np.full(24, 0.26))[[0, 24]].tolist()
            [0.26, 0.5]
        """
        u = floats(actuated_rest_lengths, "actuated_rest_lengths")
        k = len(self.actuated_indices)
        if u.shape[-1:] != (k,):
            raise _core.TensegrityInputError(
                f"actuated_rest_lengths: last axis must have {k} entries, got shape {u.shape}"
            )
        full = np.broadcast_to(self.rest_lengths, u.shape[:-1] + (self.num_members,)).copy()
        full[..., self.actuated_indices] = u
        return full

    # The paper's matrices ---------------------------------------------------------------
    def connectivity_matrix(self) -> NDArray[np.float64]:
        """(m, n) incidence matrix C: row k has +1 at node i and -1 at node j of member k.

        Example:
            >>> six_bar().connectivity_matrix().sum(axis=1).max()
            0.0
        """
        c = np.zeros((self.num_members, self.num_nodes))
        rows = np.arange(self.num_members)
        c[rows, self.members[:, 0]] = 1.0
        c[rows, self.members[:, 1]] = -1.0
        return c

    def node_matrix(self, values: ArrayLike) -> NDArray[np.float64]:
        """(n, n) symmetric matrix with ``values[k]`` at both node pairs of member k (eq. 1).

        ``node_matrix(stiffness)`` is the paper's M, ``node_matrix(rest_lengths)`` its R;
        the diagonal and non-adjacent pairs are zero.

        Example:
            >>> s = six_bar()
            >>> m = s.node_matrix(s.stiffness)
            >>> bool((m == m.T).all()), m[0, 1], m[0, 4]
            (True, 1000.0, 100.0)
        """
        v = _vector(values, np.float64, "values")
        if v.shape != (self.num_members,):
            raise _core.TensegrityInputError(f"values: must have shape ({self.num_members},)")
        out = np.zeros((self.num_nodes, self.num_nodes))
        i, j = self.members[:, 0], self.members[:, 1]
        out[i, j] = v
        out[j, i] = v
        return out

    def stiffness_node_matrix(self) -> NDArray[np.float64]:
        """The paper's stiffness matrix M (eq. 1).

        Example:
            >>> six_bar().stiffness_node_matrix()[0, 1]
            1000.0
        """
        return self.node_matrix(self.stiffness)

    def rest_length_node_matrix(self, rest_lengths: ArrayLike | None = None) -> NDArray[np.float64]:
        """The paper's rest-length matrix R (eq. 1), nominal unless ``rest_lengths`` is given.

        Example:
            >>> six_bar().rest_length_node_matrix()[0, 4]
            0.25
        """
        return self.node_matrix(self.rest_lengths if rest_lengths is None else rest_lengths)

    def control_matrix(self) -> NDArray[np.float64]:
        """(k, m) selection B with ``u = B rho`` the actuated rest lengths (eq. 5).

        Example:
            >>> six_bar().control_matrix().shape
            (24, 30)
        """
        b = np.zeros((len(self.actuated_indices), self.num_members))
        b[np.arange(len(self.actuated_indices)), self.actuated_indices] = 1.0
        return b

    def null_space_basis(self) -> NDArray[np.float64]:
        """(m - k, m) orthonormal basis N of B's null space: ``N rho`` stays fixed (eq. 6).

        Example:
            >>> s = six_bar()
            >>> float(abs(s.control_matrix() @ s.null_space_basis().T).max())
            0.0
        """
        passive = np.flatnonzero(~self.actuated)
        n = np.zeros((len(passive), self.num_members))
        n[np.arange(len(passive)), passive] = 1.0
        return n

    def output_matrix(
        self, nodes: Sequence[int], axes: Sequence[int] = (0, 1, 2)
    ) -> NDArray[np.float64]:
        """Output matrix C_out with ``y = C_out r`` for the chosen nodes and axes (eq. 4).

        ``r`` is the flat (3n,) position vector; rows run over nodes, then axes.

        Example:
            >>> c = six_bar().output_matrix([0, 1], axes=[2])
            >>> c.shape, int(c[1, 5])
            ((2, 36), 1)
        """
        node_list = _index_list(nodes, "nodes", self.num_nodes - 1)
        axis_list = _index_list(axes, "axes", 2)
        out = np.zeros((len(node_list) * len(axis_list), 3 * self.num_nodes))
        cols = (3 * node_list[:, None] + axis_list[None, :]).reshape(-1)
        out[np.arange(len(cols)), cols] = 1.0
        return out

    def __repr__(self) -> str:
        rods = int(self.is_rod.sum())
        law = "" if self.cable_law == "linear" else f", cable_law={self.cable_law}"
        return (
            f"Structure(nodes={self.num_nodes}, rods={rods}, cables={self.num_members - rods}, "
            f"actuated={len(self.actuated_indices)}{law})"
        )


def load_structure(spec: str | os.PathLike[str], argument: str = "structure") -> Structure:
    """A structure by name: ``six-bar``, ``prism:P``, a structure file (``.json``) or the
    authors' MATLAB robot file (``.mat``); errors name ``argument`` (the command-line
    option ``--structure`` everywhere).

    Example:
        >>> load_structure("prism:4") == prism(4), load_structure("six-bar") == six_bar()
        (True, True)
    """
    text = os.fspath(spec)
    if text.lower().endswith(".mat"):
        return Structure.from_matlab(text)
    return Structure._wrap(_core.structure_from_spec(argument, text))


def six_bar() -> Structure:
    """The six-bar SUPERball-style robot of ARCHITECTURE.md (24 actuated cables, 6 rods).

    Example:
        >>> s = six_bar()
        >>> round(float(np.linalg.norm(s.nominal_positions[0] - s.nominal_positions[4])), 4)
        0.2989
    """
    return Structure._wrap(_core.six_bar())


def prism(p: int) -> Structure:
    """The p-strut tensegrity prism (2p nodes; vertical cables actuated), 3 <= p <= 510.

    From p = 511 on the prism's softest deformation (the rings twisting against each
    other, stiffness falling like p^-4) is below the solver's stability threshold, so
    larger prisms are refused (``_core.MAX_PRISM_STRUTS``).

    Example:
        >>> prism(3).num_nodes
        6
    """
    return Structure._wrap(_core.prism(integer(p, "p", 3, _core.MAX_PRISM_STRUTS)))


def _with_law(core: _core.Structure, cable_law: str) -> _core.Structure:
    """``core`` under ``cable_law`` (itself when the law is already that)."""
    if not isinstance(cable_law, str):
        raise _core.TensegrityInputError(
            f"cable_law: must be 'linear' or 'tension_only', got {cable_law!r}"
        )
    return core if core.cable_law == cable_law else core.with_cable_law(cable_law)


def _unpickle(*arrays: Any) -> Structure:
    """:meth:`Structure.__reduce__`'s inverse: model arrays, nominal, law, then the rules."""
    *model, rod_radius, actuator_limits = arrays
    return Structure.from_nominal(
        *model, rod_radius=rod_radius, actuator_limits=tuple(actuator_limits)
    )


def _rules(
    rod_radius: float | None, actuator_limits: tuple[float, float] | None
) -> tuple[float | None, tuple[float, float] | None]:
    """The rule arguments as the binding takes them (None: the default)."""
    radius = None if rod_radius is None else real(rod_radius, "rod_radius")
    limits = None if actuator_limits is None else pair(actuator_limits, "actuator_limits")
    return radius, limits


def _model_arrays(
    members: ArrayLike,
    is_rod: ArrayLike,
    stiffness: ArrayLike,
    rest_lengths: ArrayLike,
    actuated: ArrayLike | None,
) -> tuple[NDArray, ...]:
    """The model's arrays in the binding's order (members, is_rod, stiffness, rest lengths,
    actuated), converted and checked for dimension; no actuated set means none actuated."""
    members_arr = indices(members, "members")
    if members_arr.ndim != 2:
        raise _core.TensegrityInputError(
            f"members: must have shape (m, 2), got {members_arr.shape}"
        )
    mask = np.zeros(members_arr.shape[0], bool) if actuated is None else actuated
    return (
        members_arr,
        _vector(is_rod, bool, "is_rod"),
        _vector(stiffness, np.float64, "stiffness"),
        _vector(rest_lengths, np.float64, "rest_lengths"),
        _vector(mask, bool, "actuated"),
    )


def _vector(values: ArrayLike, dtype: type, name: str) -> NDArray:
    """A 1-D float64 array (``dtype`` float64) or bool array (``dtype`` bool: bool input only)."""
    arr = floats(values, name) if dtype is np.float64 else flags(values, name)
    if arr.ndim != 1:
        raise _core.TensegrityInputError(f"{name}: must be 1-D, got shape {arr.shape}")
    return arr


def _index_list(values: ArrayLike, name: str, high: int) -> NDArray[np.int64]:
    """A 1-D int64 array of indices in ``[0, high]`` (integer input only)."""
    arr = indices(values, name)
    if arr.ndim != 1:
        raise _core.TensegrityInputError(
            f"{name}: must be a 1-D sequence of integers, got shape {arr.shape}"
        )
    bad = arr[(arr < 0) | (arr > high)]
    if bad.size:
        raise _core.TensegrityInputError(
            f"{name}: must be an integer in [0, {high}], got {int(bad[0])}"
        )
    return arr


def _matrix(values: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = floats(values, name)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise _core.TensegrityInputError(f"{name}: must have shape (n, 3), got {arr.shape}")
    return arr
