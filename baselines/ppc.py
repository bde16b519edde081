"""The paper's adaptive prescribed-performance formation tracker, eqs. (8)-(23).

:class:`PPCController` implements the :class:`~formation_env.controller.InnerController`
protocol, batched over ``(B, F)`` (environments, followers) with no Python loop over
either. Per follower it keeps as state: the filtered bearing psi_f (after (8)), the
heading error e3 = theta_a - theta of (14), the fault estimates rho_hat and zeta_hat of
(17)-(20) (``[right, left]``), the funnel start widths of e3..e5 and a clock.

Two variants (``PPCConfig.variant``):

- ``"printed"``: (15)-(22) as printed, with the exact 1/eps terms (``|eps|`` floored at
  ``printed_eps_floor`` only so that the arithmetic stays finite), (16) with rho_hat_nu in
  its 4th term, (20) with the ``Xi_+`` bracket, and (19)-(20) dividing by rho_hat (the true
  rho is unknown). rho_hat is still projected into [rho_min, 1] (g_hat = 1/rho_hat is
  otherwise undefined); zeta_hat is not bounded.
- ``"regularised"`` (default): 1/eps -> eps / (eps^2 + delta) in (15)-(16), rho_hat_omega in
  (16), the ``Xi_-`` bracket in (20), projection of rho_hat into [rho_min, 1] and of zeta_hat
  into [-zeta_max, zeta_max]. Measurements behind the choice: docs/paper_mapping.md.

e3 and the virtual heading (14) do not enter the torques (21)-(22) (docs/paper_mapping.md):
they are integrated and reported, and count in the funnel-violation flag.

Options beyond the paper (all off by default, and then the law above bit for bit):
``distance_normalisation="centred"`` (z1 = 0 at e1 = 0 within the same funnel),
``start_blend_time`` (a smooth start of the reference from the measured initial distance
and bearing) and ``depth_relax`` (bearing funnels that close more slowly deeper in the
tree). docs/sensitivity.md measures them. The configuration, :class:`PPCConfig`, is
:mod:`baselines.ppc_config`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt

from baselines import ppc_kernel
from baselines.funnel import (
    exp_funnel,
    normalize_asymmetric,
    normalize_centred,
    start_blend,
    transform,
    transform_gain,
    violated,
    wrap_angle,
)
from baselines.obstacle_strategy import avoidance_range, modified_bearing
from baselines.ppc_config import NORMALISATIONS, VARIANTS, PPCConfig
from formation_env.compiled.jit import AVAILABLE, contiguous
from formation_env.controller import ControllerContext
from formation_env.reference import shaped_bearing, shaped_distance
from formation_env.sensing import Sensing

Array = npt.NDArray[np.float64]

__all__ = ["NORMALISATIONS", "VARIANTS", "PPCConfig", "PPCController", "tree_depths"]


def tree_depths(parents: tuple[int, ...] | list[int]) -> np.ndarray:
    """(F,) depth of each follower in the tree: 1 for a child of the root leader (robot
    index 0), its leader's depth + 1 otherwise (``parents[k]`` = robot index of follower
    k's leader, follower j being robot j + 1)."""
    depth = np.zeros(len(parents), dtype=np.int64)
    for k in range(len(parents)):
        n, j = 1, int(parents[k])
        while j != 0:
            n, j = n + 1, int(parents[j - 1])
            if n > len(parents):
                raise ValueError(f"parents {tuple(parents)} contain a cycle")
        depth[k] = n
    return depth


class PPCController:
    """Batched adaptive PPC follower controller (12)-(22) with the obstacle strategy (6).

    Args:
        context: nominal design-time knowledge (uses ``axle_offset``, ``collision_radius``,
            ``comm_range``).
        config: :class:`PPCConfig`; default the regularised adaptive law.

        fast: run :meth:`step` in the compiled kernel of :mod:`baselines.ppc_kernel` (same
            results to rounding): ``"auto"`` when numba is installed, True, or False (the
            numpy law below); None (default): ``"auto"`` when ``context.compiled`` (the
            simulator's engine is the compiled one), else False.

    After :meth:`reset`, ``funnel_violation`` (B, F) is True where any ``|z_n| >= 1`` has
    occurred since the reset. :meth:`step` returns wheel torques (B, F, 2) [N m],
    ``[right, left]``, always finite.
    """

    STATE_CONSTANTS = ("_params", "depth_scale", "blend_time")
    """Arrays built from the config at construction: a saved state must hold the same
    (``formation_env.state_io`` refuses one that would change the law)."""

    def __init__(
        self,
        context: ControllerContext,
        config: PPCConfig | None = None,
        fast: bool | str | None = None,
    ) -> None:
        self.context = context
        self.config = PPCConfig() if config is None else config
        if fast is None:
            fast = "auto" if getattr(context, "compiled", True) else False
        if fast not in (True, False, "auto"):
            raise ValueError(f"fast must be True, False, 'auto' or None; got {fast!r}")
        if fast is True and not AVAILABLE:
            raise ValueError(
                "fast=True needs numba (pip install numba) and FORMATION_ENV_DISABLE_NUMBA unset"
            )
        self.fast = AVAILABLE if fast == "auto" else bool(fast)
        self._params = ppc_kernel.parameters(self.config, context.axle_offset)
        self._diag: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        if not context.axle_offset > 0:
            raise ValueError(
                "context.axle_offset must be > 0 (the CoM output needs a != 0), got "
                f"{context.axle_offset}"
            )
        # per follower: the bearing-rate divisor (depth_relax; exactly 1.0 when off) and the
        # start blend's duration (exactly start_blend_time without start_blend_per_level)
        levels = tree_depths(context.parents).astype(float) - 1.0
        self.depth_scale = 1.0 + self.config.depth_relax * levels
        self.blend_time = self.config.start_blend_time + self.config.start_blend_per_level * levels
        self.funnel_violation = np.zeros((0, context.num_followers), dtype=bool)
        self._allocate(0, context.num_followers)
        self._last: dict[str, np.ndarray] = {}

    # ------------------------------------------------------------------ state
    def _allocate(self, batch: int, followers: int) -> None:
        shape = (batch, followers)
        self.elapsed = np.zeros(shape)  # time since reset [s]
        self.bearing_filtered = np.zeros(shape)  # psi_f [rad]
        self.heading_error = np.zeros(shape)  # e3 = theta_a - theta [rad]
        self.effectiveness_estimate = np.ones(shape + (2,))  # rho_hat [right, left]
        self.bias_estimate = np.zeros(shape + (2,))  # zeta_hat [N m]
        self.start_width = np.ones(shape + (5,))  # rho_n(0), n = 1..5 (index 0: unused)
        self.distance_start = np.ones(shape + (2,))  # [rho^L(0), rho^U(0)]
        self.avoid_range = np.zeros(shape)  # R_a [m]
        self.start_offset = np.zeros(shape + (2,))  # [d(0) - d_des, psi(0) - psi_d] (blend)
        self.max_abs_z = np.zeros(shape + (5,))
        self.funnel_violation = np.zeros(shape, dtype=bool)

    def _ends(self) -> np.ndarray:
        c = self.config
        return np.array([c.distance_end, c.bearing_end, c.heading_end, c.linear_end, c.angular_end])

    def _rates(self) -> np.ndarray:
        c = self.config
        return np.array(
            [c.distance_rate, c.bearing_rate, c.heading_rate, c.linear_rate, c.angular_rate]
        )

    def reset(self, mask: np.ndarray, sensing: Sensing) -> None:
        """Initialise the state of the environments where ``mask`` (B,) is True.

        theta_a(0) = theta(0) (e3 = 0), psi_f(0) = psi(0), rho_hat = 1, zeta_hat = 0;
        distance funnel from d_des - R_m and D - d_des (or the configured values); e4, e5
        start widths from the virtual controls at t = 0.
        """
        mask = np.asarray(mask, dtype=bool)
        shape = sensing.distance.shape
        if self.elapsed.shape != shape:
            if not mask.all():
                raise ValueError(f"batch shape changed to {shape} on a partial reset")
            self._allocate(*shape)
        c, ctx = self.config, self.context
        dd = shaped_distance(sensing)
        near = far = dd
        if c.start_blend_time > 0:  # smooth start: the reference begins at d(0), psi(0)
            d0 = np.asarray(sensing.distance, dtype=float)
            psi_d = shaped_bearing(np.asarray(sensing.desired_bearing, dtype=float), sensing)
            offset = np.stack(
                [d0 - dd, wrap_angle(np.asarray(sensing.bearing, dtype=float) - psi_d)], axis=-1
            )
            self.start_offset[mask] = offset[mask]
            near, far = np.minimum(dd, d0), np.maximum(dd, d0)
        lower = (
            near - ctx.collision_radius
            if c.distance_start_lower is None
            else np.full(shape, c.distance_start_lower)
        )
        upper = (
            ctx.comm_range - far
            if c.distance_start_upper is None
            else np.full(shape, c.distance_start_upper)
        )
        lower = np.maximum(lower, c.distance_end * 1.0000001)
        upper = np.maximum(upper, c.distance_end * 1.0000001)
        ends = self._ends()
        m = mask
        self.elapsed[m] = 0.0
        self.bearing_filtered[m] = np.asarray(sensing.bearing, dtype=float)[m]
        self.heading_error[m] = 0.0
        self.effectiveness_estimate[m] = 1.0
        self.bias_estimate[m] = 0.0
        self.distance_start[m] = np.stack([lower, upper], axis=-1)[m]
        self.max_abs_z[m] = 0.0
        self.funnel_violation[m] = False
        # Start widths of e2..e5 (index 1..4); e1 uses distance_start.
        sw = self.start_width
        sw[m, :, 1] = c.bearing_start
        sw[m, :, 2] = max(c.heading_floor, c.heading_end)  # e3(0) = 0
        errors = self._errors(sensing)
        e4_0, e5_0 = errors["e"][..., 3], errors["e"][..., 4]
        sw[m, :, 3] = np.maximum(c.start_margin * np.abs(e4_0) + c.linear_floor, ends[3])[m]
        sw[m, :, 4] = np.maximum(c.start_margin * np.abs(e5_0) + c.angular_floor, ends[4])[m]
        ra = c.obstacle.avoid_range
        if ra is None:
            ra_all = avoidance_range(
                dd,
                c.distance_end,
                c.distance_end,
                c.bearing_end,
                ctx.collision_radius,
                c.obstacle.avoid_margin,
            )
        else:
            ra_all = np.full(shape, ra)
        self.avoid_range[m] = np.broadcast_to(ra_all, shape)[m]

    # --------------------------------------------------------------- the law
    def _distance_ref(self, sensing: Sensing) -> np.ndarray:
        """The distance reference (B, F) [m]: the (shaped) d_des, plus the start blend."""
        dd = shaped_distance(sensing)
        if self.config.start_blend_time > 0:
            blend = start_blend(self.elapsed, self.blend_time)
            dd = dd + self.start_offset[..., 0] * blend
        return dd

    def _bearing_ref(self, bearing_ref: np.ndarray, sensing: Sensing) -> np.ndarray:
        """psi_bar_d (B, F) [rad] after (6): the policy's offset, plus the start blend."""
        if self.config.start_blend_time <= 0:
            return shaped_bearing(bearing_ref, sensing)
        blend = start_blend(self.elapsed, self.blend_time)
        off = np.asarray(sensing.bearing_offset, dtype=float) + self.start_offset[..., 1] * blend
        return np.where(off != 0.0, wrap_angle(bearing_ref + off), bearing_ref)

    def _widths(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(rho^L, rho^U, widths (B,F,5), derivatives (B,F,5)) at the current clock, (10)."""
        c = self.config
        t = self.elapsed
        lo, dlo = exp_funnel(self.distance_start[..., 0], c.distance_end, c.distance_rate, t)
        up, dup = exp_funnel(self.distance_start[..., 1], c.distance_end, c.distance_rate, t)
        rates = self._rates()
        if c.depth_relax > 0:  # per follower (F, 5): the bearing rate over the depth scale
            rates = np.tile(rates, (len(self.depth_scale), 1))
            rates[:, 1] = c.bearing_rate / self.depth_scale
        w, dw = exp_funnel(self.start_width, self._ends(), rates, t[..., None])
        w = w.copy()
        dw = dw.copy()
        w[..., 0] = 0.5 * (lo + up)
        dw[..., 0] = 0.5 * (dlo + dup)
        return lo, up, w, dw

    def _errors(
        self, sensing: Sensing, bearing_filtered: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """Errors (8), normalisations (9), transforms and virtual controls (12)-(13)."""
        c, a = self.config, self.context.axle_offset
        lo, up, w, _ = self._widths()
        psi_f = self.bearing_filtered if bearing_filtered is None else bearing_filtered
        d = np.asarray(sensing.distance, dtype=float)
        psi = np.asarray(sensing.bearing, dtype=float)
        phi = wrap_angle(
            psi - np.asarray(sensing.heading_diff, dtype=float)
        )  # phi_ij = psi_ij - theta_ij
        e1 = d - self._distance_ref(sensing)  # (8), the (possibly shaped) reference
        e2 = wrap_angle(psi - psi_f)
        normalise = (
            normalize_centred if c.distance_normalisation == "centred" else normalize_asymmetric
        )
        z1 = normalise(e1, lo, up)  # (9)
        z2 = e2 / w[..., 1]
        eps1, eps2 = transform(z1), transform(z2)
        cphi, sphi = np.cos(phi), np.sin(phi)
        v_virtual = c.k_distance * eps1 * cphi - c.k_bearing * eps2 * sphi  # (12)
        omega_virtual = -(c.k_distance * eps1 * sphi + c.k_bearing * eps2 * cphi) / a  # (13)
        e3 = self.heading_error
        e4 = np.asarray(sensing.v, dtype=float) - v_virtual
        e5 = np.asarray(sensing.omega, dtype=float) - omega_virtual
        e = np.stack([e1, e2, e3, e4, e5], axis=-1)
        z = e / w
        z[..., 0] = z1
        return {"e": e, "z": z, "w": w, "lo": lo, "up": up, "phi": phi,
                "v_virtual": v_virtual, "omega_virtual": omega_virtual}  # fmt: skip

    def _inverse(self, x: np.ndarray) -> np.ndarray:
        """1/x as printed (|x| floored) or regularised x / (x^2 + delta)."""
        c = self.config
        if c.variant == "printed":
            sign = np.where(x >= 0, 1.0, -1.0)
            return sign / np.maximum(np.abs(x), c.printed_eps_floor)
        return x / (x * x + c.regularisation)

    def step(self, sensing: Sensing, dt: float) -> np.ndarray:
        """Advance the controller by ``dt`` [s]; return torques (B, F, 2) [N m], [right, left]."""
        c = self.config
        if self.elapsed.shape != sensing.distance.shape:
            raise ValueError("step() before reset() for this batch shape")
        if self.fast and AVAILABLE:
            return self._step_compiled(sensing, dt)
        self._diag = None
        geo = modified_bearing(
            sensing,
            self.avoid_range,
            c.obstacle,
            self.context.axle_offset,
            desired_distance=self._distance_ref(sensing),
        )
        psi_bar = self._bearing_ref(geo.bearing_ref, sensing)  # (6), then the offsets
        err = self._errors(sensing)
        z, w = err["z"], err["w"]
        eps = transform(z)
        gain = transform_gain(z)  # 2 / (1 - z^2)
        bad = violated(z)
        self.funnel_violation |= bad.any(axis=-1)
        self.max_abs_z = np.maximum(self.max_abs_z, np.where(np.isfinite(z), np.abs(z), np.inf))

        eps3, eps4, eps5 = eps[..., 2], eps[..., 3], eps[..., 4]
        xi4 = gain[..., 3] * eps4 / w[..., 3]  # 2 eps4 / ((1 - z4^2) rho4)
        xi5 = gain[..., 4] * eps5 / w[..., 4]
        xi_plus, xi_minus = xi4 + xi5, xi4 - xi5
        rho_hat = self.effectiveness_estimate
        zeta_hat = self.bias_estimate
        # sigma (1 - z^2) rho / (4 eps) terms of (15)-(16); (1 - z^2) = 2 / gain.
        t4 = c.sigma_linear * (2.0 / gain[..., 3]) * w[..., 3] / 4.0 * self._inverse(eps4)
        t5 = c.sigma_angular * (2.0 / gain[..., 4]) * w[..., 4] / 4.0 * self._inverse(eps5)
        half4, half5 = 0.5 * c.k_linear * eps4, 0.5 * c.k_angular * eps5
        alpha_r = half4 + half5 + zeta_hat[..., 0] + (t4 + t5) * rho_hat[..., 0]  # (15)
        rho_l_in_16 = rho_hat[..., 0] if c.variant == "printed" else rho_hat[..., 1]
        alpha_l = half4 - half5 + zeta_hat[..., 1] + t4 * rho_l_in_16 - t5 * rho_hat[..., 1]  # (16)
        g_r, g_l = 1.0 / rho_hat[..., 0], 1.0 / rho_hat[..., 1]
        x_r = xi_plus * g_r * alpha_r
        x_l = xi_minus * g_l * alpha_l
        tau_r = -x_r * g_r * alpha_r / np.hypot(x_r, c.sigma_linear)  # (21)
        tau_l = -x_l * g_l * alpha_l / np.hypot(x_l, c.sigma_angular)  # (22)
        torque = np.stack([tau_r, tau_l], axis=-1)
        torque = np.nan_to_num(torque, nan=0.0, posinf=1e12, neginf=-1e12)

        # ---- state updates (explicit Euler over dt, exact for the linear filter)
        wrapped = wrap_angle(psi_bar - self.bearing_filtered)
        self.bearing_filtered = wrap_angle(
            self.bearing_filtered + (1.0 - np.exp(-dt / c.bearing_filter_time)) * wrapped
        )  # gamma1 psi_f' + psi_f = psi_bar_d
        omega = np.asarray(sensing.omega, dtype=float)
        theta_a_dot_rel = -c.k_heading * eps3 + err["omega_virtual"]  # (14)
        self.heading_error = wrap_angle(self.heading_error + dt * (theta_a_dot_rel - omega))
        if c.adaptive:
            xi_for_left_rho = xi_plus if c.variant == "printed" else xi_minus  # (20)
            zeta_dot = np.stack([  # (17)-(18)
                xi_plus - c.bias_leak_right * zeta_hat[..., 0],
                xi_minus - c.bias_leak_left * zeta_hat[..., 1],
            ], axis=-1)  # fmt: skip
            rho_dot = np.stack([  # (19)-(20)
                c.sigma_linear * (1.0 - rho_hat[..., 0]) - xi_plus * alpha_r / rho_hat[..., 0],
                c.sigma_angular * (1.0 - rho_hat[..., 1])
                - xi_for_left_rho * alpha_l / rho_hat[..., 1],
            ], axis=-1)  # fmt: skip
            zeta_dot = np.nan_to_num(zeta_dot, nan=0.0)
            rho_dot = np.nan_to_num(rho_dot, nan=0.0)
            zeta_new = zeta_hat + dt * zeta_dot
            if c.variant == "regularised":  # projection of zeta_hat (not in the printed law)
                zeta_new = np.clip(zeta_new, -c.bias_max, c.bias_max)
            self.bias_estimate = zeta_new
            self.effectiveness_estimate = np.clip(rho_hat + dt * rho_dot, c.effectiveness_min, 1.0)
        self.elapsed = self.elapsed + dt
        self._last = {
            "z": z,
            "eps": eps,
            "width": w,
            "distance_lower": err["lo"],
            "distance_upper": err["up"],
            "bearing_ref": psi_bar,
            "bearing_filtered": self.bearing_filtered.copy(),
            "virtual_velocity": np.stack([err["v_virtual"], err["omega_virtual"]], axis=-1),
            "avoid_active": geo.active,
            "avoid_activation": geo.activation,
            "torque": torque,
        }
        return torque

    def _kernel_state(self) -> ppc_kernel.PPCState:
        """This controller's state as the compiled kernels take it
        (:class:`baselines.ppc_kernel.PPCState`). The arrays a step updates are fresh
        copies: the numpy step rebinds its state arrays, and so do the compiled ones
        (callers may hold them). The diagnostics start as the last compiled step's (zeros
        before one): an environment a step leaves out (``FormationSim.step(...,
        active=)``) keeps its rows; a stepped one overwrites all of them."""
        f64 = np.float64
        b, f = self.elapsed.shape
        last = self._diag[0] if self._diag is not None else None
        if last is not None and last.shape == (b, f, ppc_kernel.N_DIAG):
            diag = np.array(last, dtype=f64, order="C", copy=True)
        else:
            diag = np.zeros((b, f, ppc_kernel.N_DIAG))
        return ppc_kernel.PPCState(
            params=self._params[0],
            flags=self._params[1],
            elapsed=np.array(self.elapsed, dtype=f64, order="C"),
            bearing_filtered=np.array(self.bearing_filtered, dtype=f64, order="C"),
            heading_error=np.array(self.heading_error, dtype=f64, order="C"),
            rho_hat=np.array(self.effectiveness_estimate, dtype=f64, order="C"),
            zeta_hat=np.array(self.bias_estimate, dtype=f64, order="C"),
            start_width=np.ascontiguousarray(self.start_width, dtype=f64),
            distance_start=np.ascontiguousarray(self.distance_start, dtype=f64),
            avoid_range=np.ascontiguousarray(self.avoid_range, dtype=f64),
            start_offset=np.ascontiguousarray(self.start_offset, dtype=f64),
            depth_scale=np.ascontiguousarray(self.depth_scale, dtype=f64),
            blend_time=np.ascontiguousarray(self.blend_time, dtype=f64),
            max_abs_z=np.array(self.max_abs_z, dtype=f64, order="C"),
            violation=np.array(self.funnel_violation, dtype=bool, order="C"),
            diag=diag,
        )

    def _step_compiled(self, sensing: Sensing, dt: float) -> np.ndarray:
        """:meth:`step` in one compiled call (:func:`baselines.ppc_kernel.ppc_step` on the
        sensing record's :class:`~baselines.ppc_kernel.PPCInputs` and the kernel state)."""
        c = contiguous
        st = self._kernel_state()
        b, f = self.elapsed.shape
        torque = np.empty((b, f, 2))
        sensed = ppc_kernel.PPCInputs(
            *(
                c(getattr(sensing, name), np.bool_ if name.endswith("mask") else np.float64)
                for name in ppc_kernel.PPCInputs._fields
            )
        )
        args = (float(dt), sensed, st, torque)
        ppc_kernel.run(args, b, f)
        self.compiled_done(st, torque)
        return torque

    def compiled_env_step(self) -> tuple[Any, ppc_kernel.PPCState] | None:
        """``(env_step, state)`` for a fused env step (:mod:`formation_env.compiled.env_step`):
        the engine's loop with the PPC's tick (:data:`baselines.ppc_kernel.ENV_STEP`) and
        :meth:`_kernel_state`, which it updates in place; hand the state back to
        :meth:`compiled_done`. None when the compiled path is off."""
        if not (self.fast and AVAILABLE):
            return None
        return ppc_kernel.ENV_STEP, self._kernel_state()

    def compiled_done(self, state: ppc_kernel.PPCState, torque: np.ndarray) -> None:
        """Take back a :meth:`_kernel_state` after a compiled step; ``torque`` (B, F, 2)
        [N m] is the last tick's output (for :meth:`diagnostics`)."""
        self.elapsed, self.bearing_filtered = state.elapsed, state.bearing_filtered
        self.heading_error = state.heading_error
        self.effectiveness_estimate, self.bias_estimate = state.rho_hat, state.zeta_hat
        self.max_abs_z, self.funnel_violation = state.max_abs_z, state.violation
        self._diag = (state.diag, torque.copy(), self.bearing_filtered.copy())

    def _diagnostics_compiled(
        self, diag: np.ndarray, torque: np.ndarray, bearing_filtered: np.ndarray
    ) -> dict[str, np.ndarray]:
        """The ``_last`` dictionary of the numpy step, from the compiled step's buffer."""
        k = ppc_kernel
        return {
            "z": diag[..., k.D_Z : k.D_Z + 5],
            "eps": diag[..., k.D_EPS : k.D_EPS + 5],
            "width": diag[..., k.D_WIDTH : k.D_WIDTH + 5],
            "distance_lower": diag[..., k.D_LOWER],
            "distance_upper": diag[..., k.D_UPPER],
            "bearing_ref": diag[..., k.D_BEARING_REF],
            "bearing_filtered": bearing_filtered,
            "virtual_velocity": diag[..., k.D_V_VIRTUAL : k.D_W_VIRTUAL + 1],
            "avoid_active": diag[..., k.D_ACTIVE] > 0.5,
            "avoid_activation": diag[..., k.D_ACTIVATION],
            "torque": torque,
        }

    feature_size = 14
    """Length of :meth:`features`."""

    def features(self) -> np.ndarray:
        """The controller's own state for a policy's observation (B, F, 14): z1..z5 and the
        funnel widths rho_1..rho_5 of the last tick (zero before an episode's first
        tick), rho_hat [right, left] and zeta_hat / tau_max [right, left]. Estimates only,
        never fault truth."""
        shape = self.elapsed.shape
        last = self._last if self._diag is None else self._diagnostics_compiled(*self._diag)
        fresh = self.elapsed <= 0.0  # reset since the last tick
        z = (
            np.zeros(shape + (5,))
            if "z" not in last
            else np.where(fresh[..., None], 0.0, last["z"])
        )
        w = (
            np.zeros(shape + (5,))
            if "width" not in last
            else np.where(fresh[..., None], 0.0, last["width"])
        )
        return np.concatenate(
            [z, w, self.effectiveness_estimate, self.bias_estimate / self.context.torque_limit],
            axis=-1,
        )

    def diagnostics(self) -> dict[str, np.ndarray]:
        """Arrays for figures, from the last :meth:`step` (copies).

        Keys: ``z`` (B,F,5) normalised errors (9); ``eps`` (B,F,5); ``width`` (B,F,5) funnel
        widths (index 0: (rho^L + rho^U)/2); ``distance_lower``, ``distance_upper`` (B,F)
        [m]; ``bearing_ref`` psi_bar_d and ``bearing_filtered`` psi_f (B,F) [rad];
        ``virtual_velocity`` (B,F,2) [v_nu m/s, omega_nu rad/s]; ``avoid_active``,
        ``avoid_activation`` (B,F); ``torque`` (B,F,2) [N m]; ``effectiveness_estimate``
        and ``bias_estimate`` (B,F,2) [right, left]; ``heading_error`` e3 (B,F) [rad];
        ``avoid_range`` R_a (B,F) [m]; ``max_abs_z`` (B,F,5) running max since reset;
        ``funnel_violation`` (B,F).
        """
        last = self._last if self._diag is None else self._diagnostics_compiled(*self._diag)
        out = {k: np.array(v, copy=True) for k, v in last.items()}
        out.update(
            effectiveness_estimate=self.effectiveness_estimate.copy(),
            bias_estimate=self.bias_estimate.copy(),
            heading_error=self.heading_error.copy(),
            avoid_range=self.avoid_range.copy(),
            max_abs_z=self.max_abs_z.copy(),
            funnel_violation=self.funnel_violation.copy(),
        )
        return out
