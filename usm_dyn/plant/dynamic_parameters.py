"""The dynamic parameters of a USM: the vector its equations of motion are linear in (spec §10).

With ``Y(q, zeta, zeta_r, zeta_r_dot)`` the regressor of
:meth:`UsmModel.dynamics_regressor <usm_dyn.UsmModel.dynamics_regressor>`,

    Y pi = M(q) zeta_r_dot + C(q, zeta) zeta_r + D(q, zeta) zeta_r + g(q, R),

the Slotine-Li form of thesis (4.10) on every parameter (Antonelli and
Chiaverini's complete adaptive controller, the thesis's 6.2). ``pi`` holds,
link by link from the tail (the block of link i, in this order):

- ``rigid`` (10): Pinocchio's dynamic parameters of the link's rigid body,
  ``[m, m c_x, m c_y, m c_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`` [kg, kg m,
  kg m^2], the inertia about the link frame's origin
  (``pin.Inertia.toDynamicParameters``);
- ``added`` (L and M links): the structurally non-zero entries of the upper
  triangle of the slender-body added-mass matrix ``M_A`` of spec §3 about the
  link frame origin (seven: ``MA_00, MA_11, MA_15, MA_22, MA_24, MA_44,
  MA_55``) [kg, kg m, kg m^2];
- ``restoring`` (4): the weight minus the buoyancy, ``m - rho V`` [kg], and its
  moment arm, ``m r_g - rho V r_b`` [kg m] (spec §2): the link's restoring
  wrench is ``[(m - rho V) g_b; (m r_g - rho V r_b) x g_b]`` with ``g_b`` the
  gravity vector in the link frame. Weight enters only here; ``rigid``
  enters only ``M`` and ``C`` (spec §2: ``C zeta`` holds no gravity);
- ``drag`` (L and M links, 4): that link's own ``theta = [C_d1, C_d4, C_dC,
  C_dL]`` (spec §3); the thesis's AIDC shares one ``theta`` between all links.

:func:`parameter_layout` reads the values from the model (its Pinocchio
inertias, its added mass, its buoyancy model and its drag coefficients); the
symbolic regressor (:mod:`usm_dyn.codegen.generators.symbolic`) slices the same layout.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Names of a link's rigid-body parameters (Pinocchio's order).
RIGID_NAMES = ("m", "mc_x", "mc_y", "mc_z", "I_xx", "I_xy", "I_yy", "I_xz", "I_yz", "I_zz")
#: Names of a link's restoring parameters.
RESTORING_NAMES = ("w", "mr_x", "mr_y", "mr_z")
#: Names of a link's drag parameters (spec §3's theta).
DRAG_NAMES = ("C_d1", "C_d4", "C_dC", "C_dL")


@dataclass(frozen=True)
class LinkBlock:
    """Where one link's parameters sit in ``pi``.

    Attributes:
        link: Link index (0 the tail).
        rigid, restoring: Slices of ``pi``.
        added, drag: Slices of ``pi``, or None for a link without hydrodynamics.
    """

    link: int
    rigid: slice
    restoring: slice
    added: slice | None = None
    drag: slice | None = None


@dataclass(frozen=True)
class ParameterLayout:
    """The parameter vector ``pi`` of a model.

    Attributes:
        names: One per entry, ``"link<i>.<name>"`` (e.g. ``"link0.mc_z"``).
        values: The model's own values (P,).
        blocks: Per link, where its parameters sit.
        added_entries: ``(row, col)`` of the added-mass matrix entries in the
            ``added`` blocks, upper triangle, in their order.
    """

    names: tuple[str, ...]
    values: np.ndarray
    blocks: tuple[LinkBlock, ...]
    added_entries: tuple[tuple[int, int], ...]

    @property
    def size(self) -> int:
        return len(self.names)

    def indices(self, kind: str) -> np.ndarray:
        """Indices in ``pi`` of every block of ``kind`` (``rigid``, ``added``, ``restoring``, ``drag``)."""
        out = [np.arange(self.size)[getattr(b, kind)] for b in self.blocks if getattr(b, kind) is not None]
        return np.concatenate(out) if out else np.zeros(0, dtype=int)


def added_mass_entries(matrices: np.ndarray) -> tuple[tuple[int, int], ...]:
    """``(row, col)`` of the upper triangle where any link's ``M_A`` (K, 6, 6) is non-zero."""
    if matrices.size == 0:
        return ()
    nonzero = np.any(matrices != 0.0, axis=0)
    return tuple((int(r), int(c)) for r, c in zip(*np.nonzero(np.triu(nonzero))))


def parameter_layout(usm) -> ParameterLayout:
    """The layout and values of ``usm``'s parameter vector (module docstring).

    Args:
        usm: A :class:`usm_dyn.UsmModel`.
    """
    model, buoy = usm.pin_model, usm.buoyancy_model
    hydro_index = {int(i): k for k, i in enumerate(usm.hydro_links)}
    matrices = usm.added_mass.matrices
    entries = added_mass_entries(matrices)
    rows, cols = (np.array([e[i] for e in entries], dtype=int) for i in (0, 1))
    names, values, blocks, start = [], [], [], 0

    def block(prefix, labels, vals):
        nonlocal start
        names.extend(f"{prefix}.{n}" for n in labels)
        values.append(np.asarray(vals, dtype=float))
        sl = slice(start, start + len(labels))
        start += len(labels)
        return sl

    for i, jid in enumerate(int(j) for j in usm.link_joint_ids):
        prefix = f"link{i}"
        inertia, buoyancy = model.inertias[jid], buoy.inertias[jid]
        rigid = block(prefix, RIGID_NAMES, inertia.toDynamicParameters())
        k = hydro_index.get(i)
        added = None if k is None else block(prefix, [f"MA_{r}{c}" for r, c in entries], matrices[k][rows, cols])
        restoring = block(
            prefix,
            RESTORING_NAMES,
            np.r_[inertia.mass - buoyancy.mass, inertia.mass * inertia.lever - buoyancy.mass * buoyancy.lever],
        )
        drag = None if k is None else block(prefix, DRAG_NAMES, usm.theta)
        blocks.append(LinkBlock(i, rigid, restoring, added, drag))
    return ParameterLayout(tuple(names), np.concatenate(values), tuple(blocks), entries)


@dataclass(frozen=True)
class BaseParameters:
    """The identifiable combinations of ``pi``: ``pi_B = beta @ pi``, with
    ``Y pi == Y[:, independent] @ pi_B`` for every state (to rounding).

    Found numerically (:func:`base_parameters`): the regressor stacked over
    random states, its columns scaled to unit norm, then QR with column
    pivoting; the columns whose pivots stay above ``tol`` of the largest are
    independent, and every other column is their linear combination
    ``R11^-1 R12``.

    Attributes:
        independent: Indices in ``pi`` of the independent columns (r,).
        names: Their names.
        beta: The map from the full set (r, P): identity on ``independent``,
            the combination of each dependent column elsewhere.
        n_states: Random states the stack was made of.
        tol: Relative residual below which a column is in the span of the ones before it.
    """

    independent: np.ndarray
    names: tuple[str, ...]
    beta: np.ndarray
    n_states: int
    tol: float

    @property
    def count(self) -> int:
        """Number of base parameters ``r``."""
        return int(self.independent.size)


def base_parameters(usm, n_states: int | None = None, seed: int = 0, tol: float = 1e-9) -> BaseParameters:
    """The base parameters of ``usm`` (:class:`BaseParameters`).

    Args:
        usm: A :class:`usm_dyn.UsmModel`.
        n_states: Random states (positions, velocities, reference velocities
            and accelerations drawn together); default enough for three times
            as many rows as parameters.
        seed: Seed of the draw.
        tol: Relative residual below which a column is in the span of the ones before it.
    """
    from usm_dyn.plant.state import random_state

    layout = usm.parameter_layout
    n_states = n_states or int(np.ceil(3 * layout.size / usm.nv))
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n_states):
        x = random_state(usm.layout, rng)
        rows.append(usm.dynamics_regressor(x, rng.normal(size=usm.nv), rng.normal(size=usm.nv))[0])
    W = np.vstack(rows)
    scale = np.linalg.norm(W, axis=0)
    scale[scale == 0.0] = 1.0  # a column that never acts is unidentifiable
    Ws = W / scale
    # Greedy in the layout's order: a parameter is independent when its column is not in the span of the
    # independent ones before it (relative residual above tol). Unlike a pivoted QR, whose choice among
    # columns of equal norm turns on rounding, this picks the same parameters on both backends and on
    # every load: the first of each dependent set, in the order of parameter_layout.
    basis = np.zeros((W.shape[0], 0))
    independent = []
    for j in range(layout.size):
        column = Ws[:, j]
        residual = column - basis @ (basis.T @ column)
        residual -= basis @ (basis.T @ residual)  # twice is enough (Kahan, Parlett)
        norm = np.linalg.norm(residual)
        if norm > tol * max(np.linalg.norm(column), np.finfo(float).tiny):
            independent.append(j)
            basis = np.column_stack([basis, residual / norm])
    independent = np.array(independent, dtype=int)
    dependent = np.setdiff1d(np.arange(layout.size), independent)
    r = independent.size
    beta = np.zeros((r, layout.size))
    beta[np.arange(r), independent] = 1.0
    # Scaled columns: W_s[:, dep] = W_s[:, ind] @ K, so W[:, dep] = W[:, ind] @ (K * s_dep / s_ind).
    K = np.linalg.lstsq(Ws[:, independent], Ws[:, dependent], rcond=None)[0]
    beta[:, dependent] = K * scale[dependent][None, :] / scale[independent][:, None]
    return BaseParameters(independent, tuple(layout.names[i] for i in independent), beta, n_states, tol)
