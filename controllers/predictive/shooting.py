"""Multiple shooting for a predictive controller: the problem, its real-time iteration, its full solve.

The optimal control problem over ``N`` intervals (Bock and Plitt 1984; Diehl,
Bock and Schloeder 2005; Rawlings, Mayne and Diehl 2017, ch. 8), from the
measured state ``x_hat`` and the last command ``u_prev``::

    min   sum_{k<N} |y(x_k) - y_k^r|^2_Q + |u_k|^2_R + |u_k - u_{k-1}|^2_S + |y(x_N) - y_N^r|^2_{Q_N}
    s.t.  x_0 = x_hat,  u_{-1} = u_prev,
          x_{k+1} = F(x_k, u_k)                  (the model's fixed-step integrator)
          u_lo <= u_k <= u_hi                     (the actuators' limits: hard)
          |u_k - u_{k-1}| <= du_max               (optional, per step)

Each shooting node carries the previous input as a state, ``s_k = [x_k,
u_{k-1}]``, so that every cost term and constraint belongs to one stage: the
decision vector is ``w = [s_0, u_0, s_1, u_1, ..., s_N]``, and the QP of a
Newton-type step has the block structure that HPIPM's Riccati recursion
exploits (Frison and Diehl 2020).

Two solvers share the problem:

- **Gauss-Newton SQP** (:meth:`MultipleShooting.sqp`): at ``w`` the model gives
  ``F`` and its exact Jacobians ``A_k, B_k``, the output ``y`` and its Jacobian
  ``C_k``; the QP in ``dw`` has the Gauss-Newton Hessian ``2 C^T Q C`` (no
  second derivatives, positive semidefinite by construction) and is solved by
  HPIPM through casadi. One step per sample is the **real-time iteration**
  (Diehl et al. 2005): the step is taken from the previous solution shifted by
  one interval, so it tracks the optimum as it moves. Iterated until the step
  is below a tolerance, it is a full solve.
- **ipopt** (:meth:`MultipleShooting.ipopt`): the same problem as one NLP in
  casadi, from the model's symbolic step, solved to convergence (a reference:
  exact first derivatives, the same Gauss-Newton Hessian).

The model is any object with the :class:`PredictionModel` methods: the
USM's (:mod:`usm_dyn.controllers.predictive.nmpc`) or a linear test plant.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import scipy.sparse as sparse

from usm_dyn.errors import ParameterError, UsmError

#: What the Hessian's previous-input block gets beyond its cost, so that the QP is strictly
#: convex in it also without an input-rate weight [-]: far below any weight that matters.
_REGULARIZATION = 1e-9


def rk4_step(f, x, h: float, jacobian=None):
    """One classical Runge-Kutta step of ``x_dot = f(x)`` over ``h`` [s] (numpy, or casadi symbols),
    and with ``jacobian`` (``x -> (df/dx, df/du)``, numpy) its exact sensitivities by the chain
    rule through the four stages: ``(x_next, dx_next/dx, dx_next/du)``; without it ``x_next``.
    ``f`` holds the input ``u`` the sensitivities are taken with respect to."""
    k1 = f(x)
    k2 = f(x + 0.5 * h * k1)
    k3 = f(x + 0.5 * h * k2)
    k4 = f(x + h * k3)
    x_next = x + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    if jacobian is None:
        return x_next
    eye = np.eye(np.size(x))
    J1x, J1u = jacobian(x)
    J2x, J2u = jacobian(x + 0.5 * h * k1)
    J3x, J3u = jacobian(x + 0.5 * h * k2)
    J4x, J4u = jacobian(x + h * k3)
    d2x = J2x @ (eye + 0.5 * h * J1x)
    d2u = J2x @ (0.5 * h * J1u) + J2u
    d3x = J3x @ (eye + 0.5 * h * d2x)
    d3u = J3x @ (0.5 * h * d2u) + J3u
    d4x = J4x @ (eye + h * d3x)
    d4u = J4x @ (h * d3u) + J4u
    A = eye + h / 6.0 * (J1x + 2.0 * d2x + 2.0 * d3x + d4x)
    B = h / 6.0 * (J1u + 2.0 * d2u + 2.0 * d3u + d4u)
    return x_next, A, B


class PredictionModel(Protocol):
    """What :class:`MultipleShooting` needs of a model (numpy arrays; sizes ``n_x``, ``n_u``, ``n_y``)."""

    n_x: int
    n_u: int
    n_y: int

    def step(self, x: np.ndarray, u: np.ndarray, sensitivities: bool = True) -> tuple:
        """``(F(x, u), dF/dx, dF/du)``: one interval of the fixed-step integrator, exactly differentiated
        (without ``sensitivities``: ``(F(x, u), None, None)``, for a shift or a prediction)."""

    def output(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(y(x), dy/dx)``: what the cost tracks."""

    def symbolic_step(self, x, u):
        """``F(x, u)`` on casadi symbols (the same integrator; for :meth:`MultipleShooting.ipopt`)."""

    def symbolic_output(self, x):
        """``y(x)`` on casadi symbols."""


@dataclass(frozen=True, eq=False)
class ShootingCost:
    """The weights and bounds of the problem (see the module docstring).

    Attributes:
        horizon: ``N``, the number of shooting intervals (>= 1).
        Q: Output weight (n_y, n_y), symmetric positive semidefinite.
        R: Input weight (n_u, n_u), symmetric positive semidefinite.
        S: Input-rate weight (n_u, n_u), symmetric positive semidefinite.
        Q_N: Terminal output weight (n_y, n_y).
        u_lower, u_upper: Input bounds (n_u,) (``-inf``/``inf``: none).
        du_max: Largest change of each input over one interval (n_u,) (``inf``: none; None: no constraint).
    """

    horizon: int
    Q: np.ndarray
    R: np.ndarray
    S: np.ndarray
    Q_N: np.ndarray
    u_lower: np.ndarray
    u_upper: np.ndarray
    du_max: np.ndarray | None = None

    def __post_init__(self) -> None:
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, (int, np.integer)) or self.horizon < 1:
            raise ParameterError(f"horizon: expected a whole number of intervals >= 1, got {self.horizon!r}")
        for name in ("Q", "R", "S", "Q_N", "u_lower", "u_upper", "du_max"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=float))
        for name in ("Q", "R", "S", "Q_N"):
            M = getattr(self, name)
            if M.ndim != 2 or M.shape[0] != M.shape[1] or not np.all(np.isfinite(M)) or not np.allclose(M, M.T):
                raise ParameterError(f"{name}: expected a finite symmetric matrix, got shape {M.shape}")
            if np.linalg.eigvalsh(M).min() < -1e-12 * max(1.0, np.abs(M).max()):
                raise ParameterError(f"{name}: expected a positive semidefinite weight (a weight is >= 0)")
        if np.any(self.u_lower > self.u_upper):
            raise ParameterError("u_lower, u_upper: expected u_lower <= u_upper")
        if self.du_max is not None and (np.any(np.isnan(self.du_max)) or np.any(self.du_max <= 0)):
            raise ParameterError("du_max: expected positive values (inf: no limit)")


@dataclass(frozen=True, eq=False)
class ShootingSolution:
    """One solve.

    Attributes:
        u: The first input ``u_0`` (n_u,): what is applied.
        x: The predicted states (N + 1, n_x).
        inputs: The planned inputs (N, n_u).
        iterations: SQP steps (or ipopt iterations) taken.
        converged: Whether the solve met its tolerance (the real-time iteration: always, by definition).
        solve_time: Wall time of the solve [s] (linearisation, QP and update).
        status: The QP (or NLP) solver's status ("" when it succeeded).
        w: The decision vector (the next sample's warm start, :meth:`MultipleShooting.shifted`).
    """

    u: np.ndarray
    x: np.ndarray
    inputs: np.ndarray
    iterations: int
    converged: bool
    solve_time: float
    status: str
    w: np.ndarray


def _square_root(M: np.ndarray) -> np.ndarray:
    """``L`` with ``L^T L = M`` for a symmetric positive semidefinite weight ``M``."""
    eigenvalues, V = np.linalg.eigh(M)
    return (V * np.sqrt(np.clip(eigenvalues, 0.0, None))).T


class _BlockPattern:
    """A sparse matrix's pattern from dense blocks (and diagonals), and the permutation that
    puts each block's entries (row-major) into casadi's column-compressed order."""

    def __init__(self, shape: tuple[int, int], blocks: list[tuple[int, int, int, int, bool]]):
        import casadi as ca

        rows, cols = [], []
        for r0, c0, nr, nc, diagonal in blocks:
            if diagonal:
                rows.append(r0 + np.arange(nr))
                cols.append(c0 + np.arange(nr))
            else:
                rr, cc = np.meshgrid(np.arange(nr), np.arange(nc), indexing="ij")
                rows.append(r0 + rr.ravel())
                cols.append(c0 + cc.ravel())
        rows, cols = np.concatenate(rows), np.concatenate(cols)
        csc = sparse.csc_matrix((np.arange(1, rows.size + 1, dtype=float), (rows, cols)), shape=shape)
        csc.sort_indices()
        if csc.nnz != rows.size:
            raise UsmError("internal: overlapping blocks in a QP pattern")
        self.order = csc.data.astype(int) - 1
        self.sparsity = ca.Sparsity(shape[0], shape[1], csc.indptr.tolist(), csc.indices.tolist())

    def nonzeros(self, values: list[np.ndarray]) -> np.ndarray:
        """The nonzeros of the blocks' ``values`` (each as its block, a diagonal as a vector), in
        casadi's column-compressed order."""
        return np.concatenate([np.ravel(v) for v in values])[self.order]


class MultipleShooting:
    """The problem of the module docstring for one model and cost, built once.

    Args:
        model: The prediction model (:class:`PredictionModel`).
        cost: Weights, horizon and bounds.
        tolerance: The full solve's tolerance on the largest step (SQP) or the NLP error (ipopt).
        qp_tolerance: HPIPM's absolute tolerances on its residuals (stationarity, equality,
            inequality, complementarity): with the pose weighted by 1e4, tighter ones stall its
            iteration in double precision.
    """

    def __init__(self, model: PredictionModel, cost: ShootingCost, tolerance: float = 1e-8, qp_tolerance=1e-6):
        import casadi as ca

        self.model, self.cost = model, cost
        nx, nu, N = model.n_x, model.n_u, cost.horizon
        for name, M, n in (
            ("Q", cost.Q, model.n_y),
            ("R", cost.R, nu),
            ("S", cost.S, nu),
            ("Q_N", cost.Q_N, model.n_y),
        ):
            if np.shape(M) != (n, n):
                raise ParameterError(f"{name}: expected a {n}x{n} weight for this model, got {np.shape(M)}")
        for name in ("u_lower", "u_upper"):
            if np.shape(getattr(cost, name)) != (nu,):
                raise ParameterError(f"{name}: expected {nu} values, got shape {np.shape(getattr(cost, name))}")
        self.tolerance = tolerance
        self._cost_scale = max(float(np.abs(M).max()) for M in (cost.Q, cost.R, cost.S, cost.Q_N)) or 1.0
        self.ns = ns = nx + nu
        self.stride = ns + nu
        self.nw = N * self.stride + ns
        self.rated = cost.du_max is not None
        ng = nu if self.rated else 0
        self.rows_per_stage = ns + ng
        n_rows = N * self.rows_per_stage
        hessian_blocks = [(k * self.stride, k * self.stride, self.stride, self.stride, False) for k in range(N)]
        hessian_blocks.append((N * self.stride, N * self.stride, ns, ns, False))
        self._H = _BlockPattern((self.nw, self.nw), hessian_blocks)
        a_blocks = []
        for k in range(N):
            r, c = k * self.rows_per_stage, k * self.stride
            a_blocks += [(r, c, ns, self.stride, False), (r, c + self.stride, ns, ns, True)]
            if self.rated:
                a_blocks += [(r + ns, c + nx, nu, nu, True), (r + ns, c + ns, nu, nu, True)]
        self._A = _BlockPattern((n_rows, self.nw), a_blocks)
        # HPIPM's "speed" mode, at most 50 iterations (it takes 5 to 10; one QP in about a thousand
        # of a thesis-motion run stalls, and the controller then applies its last plan, shifted).
        options = {
            "N": N,
            "nx": [ns] * (N + 1),
            "nu": [nu] * N + [0],
            "ng": [ng] * N + [0],
            "print_time": False,
            "error_on_fail": False,
            "hpipm": {
                "iter_max": 50,
                "mode": "speed",
                "res_g_max": qp_tolerance,
                "res_b_max": qp_tolerance,
                "res_d_max": qp_tolerance,
                "res_m_max": qp_tolerance,
            },
        }
        self._qp = ca.conic("nmpc_qp", "hpipm", {"h": self._H.sparsity, "a": self._A.sparsity}, options)
        self._nlp = None

    # ------------------------------------------------------------------ layout
    def states(self, w: np.ndarray) -> np.ndarray:
        """The predicted states ``x_0..x_N`` in ``w`` (N + 1, n_x)."""
        N, nx = self.cost.horizon, self.model.n_x
        return np.stack([w[k * self.stride : k * self.stride + nx] for k in range(N + 1)])

    def inputs(self, w: np.ndarray) -> np.ndarray:
        """The planned inputs ``u_0..u_{N-1}`` in ``w`` (N, n_u)."""
        N, ns, nu = self.cost.horizon, self.ns, self.model.n_u
        return np.stack([w[k * self.stride + ns : k * self.stride + ns + nu] for k in range(N)])

    def assemble(self, x: np.ndarray, inputs: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """``w`` of the states ``x`` (N + 1, n_x), the inputs (N, n_u) and the last command."""
        N = self.cost.horizon
        previous = np.vstack([u_prev, inputs])
        parts = []
        for k in range(N):
            parts += [x[k], previous[k], inputs[k]]
        parts += [x[N], previous[N]]
        return np.concatenate(parts)

    def cold_start(self, x0: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """Every node at ``x0`` and every input at ``u_prev``: the first sample's guess."""
        N = self.cost.horizon
        return self.assemble(np.tile(x0, (N + 1, 1)), np.tile(u_prev, (N, 1)), u_prev)

    def shifted(self, w: np.ndarray) -> np.ndarray:
        """``w`` moved one interval on: node ``k`` takes node ``k + 1``'s values, and the new last
        interval repeats the last input from the last node, through the model (the standard shift
        of a receding horizon: Diehl et al. 2005)."""
        x, inputs = self.states(w), self.inputs(w)
        x_last = self.model.step(x[-1], inputs[-1], sensitivities=False)[0]
        return self.assemble(np.vstack([x[1:], x_last]), np.vstack([inputs[1:], inputs[-1]]), inputs[0])

    # -------------------------------------------------------- Gauss-Newton SQP
    def _qp_step(self, w: np.ndarray, s_hat: np.ndarray, y_ref: np.ndarray):
        """The Gauss-Newton QP at ``w`` (module docstring), solved: ``(dw, status)``."""
        m, c = self.model, self.cost
        N, nx, nu, ns = c.horizon, m.n_x, m.n_u, self.ns
        hess, grad, a_values, lba, uba = [], [], [], [], []
        lbx, ubx = np.full(self.nw, -np.inf), np.full(self.nw, np.inf)
        eye_u = np.eye(nu)
        for k in range(N + 1):
            o = k * self.stride
            x, v = w[o : o + nx], w[o + nx : o + ns]
            y, C = m.output(x)
            e = y - y_ref[k]
            QC = (c.Q_N if k == N else c.Q) @ C
            size = ns if k == N else self.stride
            H = np.zeros((size, size))
            g = np.zeros(size)
            H[:nx, :nx] = 2.0 * C.T @ QC
            g[:nx] = 2.0 * QC.T @ e
            H[nx:ns, nx:ns] += _REGULARIZATION * np.eye(nu)
            if k < N:
                u = w[o + ns : o + self.stride]
                d = u - v
                H[ns:, ns:] += 2.0 * (c.R + c.S)
                H[nx:ns, nx:ns] += 2.0 * c.S
                H[ns:, nx:ns] -= 2.0 * c.S
                H[nx:ns, ns:] -= 2.0 * c.S
                g[ns:] += 2.0 * (c.R @ u + c.S @ d)
                g[nx:ns] -= 2.0 * c.S @ d
                F, A, B = m.step(x, u)
                block = np.zeros((ns, self.stride))
                block[:nx, :nx], block[:nx, ns:], block[nx:, ns:] = A, B, eye_u
                s_next = w[o + self.stride : o + self.stride + ns]
                gap = np.concatenate([F, u]) - s_next
                a_values += [block, -np.ones(ns)]
                lba.append(-gap)
                uba.append(-gap)
                if self.rated:
                    a_values += [-np.ones(nu), np.ones(nu)]
                    lba.append(-c.du_max - d)
                    uba.append(c.du_max - d)
                lbx[o + ns : o + self.stride] = c.u_lower - u
                ubx[o + ns : o + self.stride] = c.u_upper - u
            hess.append(H)
            grad.append(g)
        lbx[:ns] = ubx[:ns] = s_hat - w[:ns]
        # The cost scaled to a unit largest weight: HPIPM's tolerances are absolute, and the
        # pose's weights (1e4 and more) would otherwise ask it for a relative 1e-10.
        scale = 1.0 / self._cost_scale
        dw, stats = self._solve_qp(
            h=scale * self._H.nonzeros(hess),
            g=scale * np.concatenate(grad),
            a=self._A.nonzeros(a_values),
            lba=np.concatenate(lba),
            uba=np.concatenate(uba),
            lbx=lbx,
            ubx=ubx,
        )
        status = "" if stats.get("success", False) else str(stats.get("return_status", "failed"))
        return dw, status

    def _solve_qp(self, **inputs) -> tuple[np.ndarray, dict]:
        """The QP solver called on its inputs' nonzeros through casadi's buffers: no copy into
        casadi matrices, which costs more than the solve at these sizes (60 thousand nonzeros).
        ``(dw, the solver's statistics)``."""
        qp = self._qp
        buffer, call = qp.buffer()
        # every argument and result set: the solver interfaces read and write them all
        held = [np.zeros(qp.nnz_in(i)) for i in range(qp.n_in())]
        for name, value in inputs.items():
            held[qp.index_in(name)] = np.ascontiguousarray(value, dtype=float)
        results = [np.zeros(qp.nnz_out(i)) for i in range(qp.n_out())]
        for i, value in enumerate(held):
            buffer.set_arg(i, memoryview(value))
        for i, value in enumerate(results):
            buffer.set_res(i, memoryview(value))
        call()
        return results[qp.index_out("x")], buffer.stats()

    def sqp(self, w0, x_hat, u_prev, y_ref, max_iterations: int = 1) -> ShootingSolution:
        """Gauss-Newton SQP from the guess ``w0``: ``max_iterations`` = 1 is the real-time
        iteration; more iterate until the largest step is below :attr:`tolerance`.

        Args:
            w0: The guess (:meth:`shifted` of the last solution, or :meth:`cold_start`).
            x_hat: The measured state (n_x,).
            u_prev: The last command (n_u,).
            y_ref: The output references ``y_0^r..y_N^r`` (N + 1, n_y).
            max_iterations: SQP steps at most (>= 1).
        """
        start = time.perf_counter()
        y_ref = self._references(y_ref)
        s_hat = np.concatenate([x_hat, u_prev])
        w = np.array(w0, dtype=float)
        iterations, converged, status = 0, max_iterations == 1, ""
        while iterations < max_iterations:
            dw, status = self._qp_step(w, s_hat, y_ref)
            iterations += 1
            if status:
                converged = False
                break
            w = w + dw
            if max_iterations > 1 and np.max(np.abs(dw)) <= self.tolerance:
                converged = True
                break
        return self._solution(w, iterations, converged, time.perf_counter() - start, status)

    # ------------------------------------------------------------------ ipopt
    def _build_nlp(self):
        import casadi as ca

        m, c = self.model, self.cost
        N, nx, nu, ns = c.horizon, m.n_x, m.n_u, self.ns
        w = ca.MX.sym("w", self.nw)
        s_hat = ca.MX.sym("s_hat", ns)
        y_ref = ca.MX.sym("y_ref", m.n_y, N + 1)
        root = {name: ca.DM(_square_root(getattr(c, name))) for name in ("Q", "R", "S", "Q_N")}
        residuals, g, lbg, ubg = [], [w[:ns] - s_hat], [np.zeros(ns)], [np.zeros(ns)]
        for k in range(N + 1):
            o = k * self.stride
            x, v = w[o : o + nx], w[o + nx : o + ns]
            residuals.append(root["Q_N" if k == N else "Q"] @ (m.symbolic_output(x) - y_ref[:, k]))
            if k < N:
                u = w[o + ns : o + self.stride]
                residuals += [root["R"] @ u, root["S"] @ (u - v)]
                g.append(ca.vertcat(m.symbolic_step(x, u), u) - w[o + self.stride : o + self.stride + ns])
                lbg.append(np.zeros(ns))
                ubg.append(np.zeros(ns))
                if self.rated:
                    g.append(u - v)
                    lbg.append(-c.du_max)
                    ubg.append(c.du_max)
        r = ca.vertcat(*residuals)
        p = ca.vertcat(s_hat, ca.vec(y_ref))
        g = ca.vertcat(*g)
        # The Gauss-Newton Hessian of the least-squares cost, as the SQP's: the second derivatives
        # of the dynamics would cost far more than the iterations they save here.
        lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.shape[0])
        J_r = ca.jacobian(r, w)
        hessian = ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [ca.triu(2.0 * lam_f * (J_r.T @ J_r))])
        options = {
            "print_time": False,
            "hess_lag": hessian,
            "ipopt": {"print_level": 0, "sb": "yes", "tol": max(self.tolerance, 1e-8), "max_iter": 200},
        }
        lbx, ubx = np.full(self.nw, -np.inf), np.full(self.nw, np.inf)
        for k in range(N):
            o = k * self.stride + ns
            lbx[o : o + nu], ubx[o : o + nu] = c.u_lower, c.u_upper
        solver = ca.nlpsol("nmpc_nlp", "ipopt", {"x": w, "p": p, "f": ca.sumsqr(r), "g": g}, options)
        self._nlp = (solver, np.concatenate(lbg), np.concatenate(ubg), lbx, ubx)

    def ipopt(self, w0, x_hat, u_prev, y_ref) -> ShootingSolution:
        """The problem solved to convergence by ipopt from the guess ``w0`` (arguments as :meth:`sqp`)."""
        start = time.perf_counter()
        if self._nlp is None:
            self._build_nlp()
        solver, lbg, ubg, lbx, ubx = self._nlp
        y_ref = self._references(y_ref)
        p = np.concatenate([x_hat, u_prev, y_ref.ravel()])  # column-major vec of (n_y, N + 1)
        out = solver(x0=np.clip(w0, lbx, ubx), p=p, lbg=lbg, ubg=ubg, lbx=lbx, ubx=ubx)
        stats = solver.stats()
        ok = bool(stats.get("success", False))
        w = np.asarray(out["x"]).reshape(-1)
        return self._solution(
            w, int(stats.get("iter_count", 0)), ok, time.perf_counter() - start, "" if ok else stats["return_status"]
        )

    # ---------------------------------------------------------------- shared
    def _references(self, y_ref) -> np.ndarray:
        y_ref = np.asarray(y_ref, dtype=float)
        shape = (self.cost.horizon + 1, self.model.n_y)
        if y_ref.shape != shape or not np.all(np.isfinite(y_ref)):
            raise ParameterError(f"y_ref: expected finite references of shape {shape}, got {y_ref.shape}")
        return y_ref

    def _solution(self, w, iterations, converged, solve_time, status) -> ShootingSolution:
        inputs = self.inputs(w)
        return ShootingSolution(
            inputs[0].copy(), self.states(w), inputs, iterations, converged, solve_time, status, np.array(w)
        )
