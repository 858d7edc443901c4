"""Closed-loop turbulence simulation and the 20-minute FMSS study (paper Fig. 6-9, 11-13).

Closed loop (paper Fig. 5, Eq. 11) per design, one linear time-invariant system driven by the
CETI white noise ``n``:

    x'  = A x + B u,               u  = M_d v + K_d x + d        (plant, decoupling, CETI at u)
    xc' = Ac xc + Bc e,            v  = Cc xc + Dc e,  e = r - C x,  r = 0   (PI/PID per channel)
    g'  = -diag(a) g + diag(K) n,  d  = M_g g                    (CETI gust filters, mapping)

Adding ``d`` at the plant input is the paper's ``u_d = M_d^-1 d`` at the decoupled input.

Discretisation is exact: ``X_k+1 = Phi X_k + w_k`` with ``Phi = e^(F dt)`` and
``w_k ~ N(0, Q_d)``, ``Q_d = int_0^dt e^(F s) G G^T e^(F^T s) ds`` (Van Loan 1978).  Designs share
the turbulence: the CETI block of ``w_k`` is the same for every design (the filters do not see the
loop), and the rest is drawn from its conditional distribution given it, so that comparisons
between presets are paired (common random numbers) and still exact.

The recursion runs in a compiled kernel (numba) over time, for the whole batch (designs x seeds)
at once, chunk by chunk; each chunk goes straight on into the lead's NonlinearSVC (streamed with
its state), so memory stays bounded and the progress bar moves.

A realisation is fixed by the seed and the design alone (:class:`NoiseStreams`): the gust noise
comes from one stream per seed (:func:`gust_generator`, also what the ROS plant_sim draws), each
design's conditional loop noise from a stream of its own keyed by seed and design name
(:func:`loop_generator`).  Streams are drawn in sequence, so neither the chunk length nor the
other designs of a batch change a run: ``simulate_fmss([ads33, new], seeds=(1,))`` gives ads33
the same FMSS as ``simulate_fmss([ads33], seeds=(1,))`` (tested).
The rigid-body states and their
derivatives ``A x + B u`` become the kinetosis inputs through
:func:`kinetosis_ros.models.frames.head_inputs_from_body_states` (SPEC §1).
"""
import functools
import math
import time
import zlib
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

from kinetosis_ros.contract import AXES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight.decoupling import CHANNEL_OF_AXIS
from kinetosis_ros.flight.plant import STATE_NAMES
from kinetosis_ros.models.jit import batch_in_threads, njit

DEFAULT_DT_S = 0.05
"""Sample interval of the study, s: the loop is discretised exactly, and the kinetosis model's
fastest mode (~1.6 rad/s) and the fastest crossover (~7 rad/s) are far below Nyquist (63 rad/s)."""
DEFAULT_DURATION_S = 1200.0
"""Exposure of the paper: 20 minutes."""
N_PLANT = len(STATE_NAMES)


class StudyOptionError(InputError):
    """A study option out of its range.  ``field`` names it; the message names the fields as
    the dataclass does, :meth:`message` as the caller spells them (the CLI: its options)."""

    def __init__(self, field, problem):
        self.field = field
        self.problem = problem        # may name other fields as {field_name}
        super().__init__(self.message())

    def message(self, names=None):
        names = names or {}
        spelled = {f: names.get(f, f) for f in STUDY_OPTION_FIELDS}
        return f"{spelled[self.field]} {self.problem.format(**spelled)}"


STUDY_OPTION_FIELDS = ("turbulence", "seeds", "duration_s", "dt_s", "scale")


def check_study_options(turbulence="medium", seeds=4, duration_s=DEFAULT_DURATION_S,
                        dt_s=DEFAULT_DT_S, scale=1.0):
    """The rules every turbulence study's options obey (``study``, ``drb-sweep``, the
    synthesis problem): one home.  Raises :class:`StudyOptionError`."""
    from kinetosis_ros.flight.turbulence import W20_KT

    if turbulence not in W20_KT:
        raise StudyOptionError("turbulence", f"must be one of {', '.join(W20_KT)}, got "
                                             f"{turbulence!r}")
    if not (isinstance(seeds, (int, np.integer)) and seeds >= 1):
        raise StudyOptionError("seeds", f"must be at least 1, got {seeds}")
    for name, value in (("duration_s", duration_s), ("dt_s", dt_s), ("scale", scale)):
        if not (math.isfinite(value) and value > 0):
            raise StudyOptionError(name, f"must be positive, got {value}")
    if dt_s > duration_s:
        raise StudyOptionError("dt_s", "must not exceed {duration_s}")


@dataclass(frozen=True, eq=False)
class ClosedLoop:
    """Continuous closed loop ``X' = F X + G n`` with ``X = [x (9), xc, g (CETI gusts)]``.

    ``derivative_rows`` maps X to the plant state derivatives ``x' = A x + B u``;
    ``control_rows`` maps X to the plant input u (%, control deflections plus the
    control-equivalent turbulence); ``deflection_rows`` to the control deflections alone (%,
    at the rotor: after the actuator and delay when there are any): the control activity.
    """

    F: np.ndarray
    G: np.ndarray
    n_controller: int
    n_ceti: int
    derivative_rows: np.ndarray
    control_rows: np.ndarray
    deflection_rows: np.ndarray = None
    name: str = ""

    @property
    def n(self):
        return self.F.shape[0]

    @property
    def ceti_slice(self):
        return slice(self.n - self.n_ceti, self.n)

    def poles(self):
        return np.linalg.eigvals(self.F)


def controller_state_space(gains):
    """Minimal state space (Ac, Bc, Cc, Dc) of one channel controller (controllable canonical
    form of scipy.signal.tf2ss: the matrices python-control's tf2ss gives without slycot, at a
    fraction of the cost, which the synthesis's thousands of loops need)."""
    import scipy.signal

    num, den = gains.numerator_denominator()
    A, B, C, D = scipy.signal.tf2ss(num, den)
    return (np.atleast_2d(A), np.atleast_2d(B), np.atleast_2d(C), np.atleast_2d(D))


@functools.lru_cache(maxsize=16)
def input_dynamics(unmodelled, n_inputs):
    """State space (Ae, Be, Ce, De) of :class:`~kinetosis_ros.flight.acah.UnmodelledDynamics`
    (actuator and Pade delay) on each of ``n_inputs`` control inputs; None if it is identity."""
    import control

    if unmodelled is None or (not unmodelled.has_actuator and unmodelled.delay_s == 0):
        return None
    sys = control.ss(unmodelled.transfer_function())
    eye = np.eye(n_inputs)
    return (np.kron(eye, sys.A), np.kron(eye, sys.B), np.kron(eye, sys.C),
            float(sys.D[0, 0]) * eye)


def closed_loop(design, ceti, unmodelled=None):
    """Assemble the closed loop of an :class:`~kinetosis_ros.flight.design.ACAHDesign` under CETI.

    ``unmodelled`` (:class:`~kinetosis_ros.flight.acah.UnmodelledDynamics`, optional) puts an
    actuator and a (Pade) delay between the control law and the rotor on every input; the
    turbulence still enters at the plant input (it is control-*equivalent*).
    """
    plant, dec = design.plant, design.decoupling
    blocks = [controller_state_space(design.gains[axis]) for axis in AXES]
    nc = sum(b[0].shape[0] for b in blocks)
    Ac = scipy.linalg.block_diag(*[b[0] for b in blocks]) if nc else np.zeros((0, 0))
    Bc = scipy.linalg.block_diag(*[b[1] for b in blocks])
    Cc = scipy.linalg.block_diag(*[b[2] for b in blocks])
    Dc = np.diag([float(b[3][0, 0]) for b in blocks])
    # Channel order of the controllers is AXES = (heave, roll, pitch, yaw) = outputs (w, phi, theta, psi).
    assert tuple(CHANNEL_OF_AXIS[a] for a in AXES) == dec.output_names
    C = dec.C
    A, B, M, K = plant.A, plant.B, dec.M_d, dec.K_d
    At, Gt, Ct = ceti.state_space()
    ng = At.shape[0]
    nu = B.shape[1]
    ext = input_dynamics(unmodelled, nu)
    ne = 0 if ext is None else ext[0].shape[0]
    n = N_PLANT + nc + ne + ng
    c, e, g = slice(N_PLANT, N_PLANT + nc), slice(N_PLANT + nc, N_PLANT + nc + ne), \
        slice(N_PLANT + nc + ne, n)
    # commanded u_c = M (Cc xc - Dc C x) + K x; at the rotor u = De u_c + Ce xe (or u_c) + d
    U_cmd = np.zeros((nu, n))
    U_cmd[:, :N_PLANT] = K - M @ Dc @ C
    U_cmd[:, c] = M @ Cc
    F = np.zeros((n, n))
    if ext is None:
        U = U_cmd.copy()
    else:
        Ae, Be, Ce, De = ext
        U = De @ U_cmd
        U[:, e] += Ce
        F[e] = Be @ U_cmd
        F[e, e] += Ae
    deflection = U.copy()
    U[:, g] = Ct                                   # d = Ct g
    F[:N_PLANT, :N_PLANT] = A
    F[:N_PLANT] += B @ U
    F[c, :N_PLANT] = -Bc @ C
    F[c, c] = Ac
    F[g, g] = At
    G = np.zeros((n, ng))
    G[g] = Gt
    return ClosedLoop(F=F, G=G, n_controller=nc, n_ceti=ng, derivative_rows=F[:N_PLANT].copy(),
                      control_rows=U, deflection_rows=deflection, name=design.name)


def van_loan(F, G, dt):
    """Exact discretisation of ``X' = F X + G n`` (unit white noise): Phi and Q_d.

    Van Loan's block exponential contains ``e^(-F h)``, which overflows for fast stable modes
    (a Pade delay of a few ms has poles at ~1e4 rad/s), so it is taken over a sub-step
    ``h = dt / 2^k`` with ``||F|| h <= 30`` (so ordinary loops take one exponential) and doubled
    k times, exactly:
    ``Phi_2h = Phi_h^2``, ``Q_2h = Q_h + Phi_h Q_h Phi_h^T``.
    """
    n = F.shape[0]
    k = max(0, math.ceil(math.log2(max(np.linalg.norm(F, 1) * dt / 30.0, 1e-300))))
    h = dt / 2 ** k
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n] = -F
    M[:n, n:] = G @ G.T
    M[n:, n:] = F.T
    E = scipy.linalg.expm(M * h)
    Phi = E[n:, n:].T
    Q = Phi @ E[:n, n:]
    for _ in range(k):
        Q = Q + Phi @ Q @ Phi.T
        Phi = Phi @ Phi
    return Phi, 0.5 * (Q + Q.T)


def _psd_sqrt(Q):
    """A square root S with S S^T = Q for a symmetric positive semi-definite Q."""
    w, V = np.linalg.eigh(0.5 * (Q + Q.T))
    return V * np.sqrt(np.clip(w, 0.0, None))


@dataclass(frozen=True, eq=False)
class DiscreteLoops:
    """Exact discrete recursions of several closed loops padded to a common size.

    ``Phi`` (D, n, n); ``S_t`` (m, m) shared CETI noise root; ``H`` (D, n, m) conditional mean
    gain of the non-CETI noise given the CETI noise; ``S_r`` (D, n, n) root of its conditional
    covariance; ``deriv`` (D, 9, n), ``controls`` and ``deflections`` (D, 4, n) output maps; ``loop_index`` per
    design, where its non-CETI states sit in the padded vector.
    """

    Phi: np.ndarray
    S_t: np.ndarray
    H: np.ndarray
    S_r: np.ndarray
    deriv: np.ndarray
    controls: np.ndarray
    deflections: np.ndarray
    ceti_index: np.ndarray
    dt_s: float
    names: tuple = field(default=())
    loop_index: tuple = field(default=())


def gust_discretization(A_g, G_g, dt_s):
    """Exact discretisation of the CETI gust filters alone, ``g' = A_g g + G_g n``: their
    transition ``Phi_g`` and the root ``S_t`` of their noise covariance.  The filters do not
    see the loop, so this is the gust block of every design's discretisation and of the ROS
    plant's (``flight.sampled.StudyTurbulence``), bit for bit."""
    Phi_g, Q_g = van_loan(A_g, G_g, dt_s)
    return Phi_g, np.linalg.cholesky(Q_g)


def discretize(loops, dt_s):
    """Exact discretisation of a list of :class:`ClosedLoop` with shared CETI noise."""
    n = max(loop.n for loop in loops)
    m = loops[0].n_ceti
    gusts = loops[0].ceti_slice
    A_g, G_g = loops[0].F[gusts, gusts], loops[0].G[gusts]
    for loop in loops:
        s = loop.ceti_slice
        if loop.n_ceti != m or not (np.array_equal(loop.F[s, s], A_g)
                                    and np.array_equal(loop.G[s], G_g)):
            raise InputError("designs must share the same CETI model")
    Phi_g, S_t = gust_discretization(A_g, G_g, dt_s)
    D = len(loops)
    Phi = np.zeros((D, n, n))
    H = np.zeros((D, n, m))
    S_r = np.zeros((D, n, n))
    deriv = np.zeros((D, N_PLANT, n))
    controls = np.zeros((D, 4, n))
    deflections = np.zeros((D, 4, n))
    # The CETI states are stored last in every padded vector so that their index is common.
    ceti_index = np.arange(n - m, n)
    loop_index = []
    for i, loop in enumerate(loops):
        Phi_i, Q_i = van_loan(loop.F, loop.G, dt_s)
        idx = _padded_index(loop, n)
        Phi[i][np.ix_(idx, idx)] = Phi_i
        Phi[i][np.ix_(ceti_index, ceti_index)] = Phi_g    # one gust block for all, bit for bit
        t = np.arange(loop.n - m, loop.n)
        r = np.arange(loop.n - m)
        Q_tt, Q_rt, Q_rr = Q_i[np.ix_(t, t)], Q_i[np.ix_(r, t)], Q_i[np.ix_(r, r)]
        gain = Q_rt @ np.linalg.inv(Q_tt)
        H[i][idx[r]] = gain
        H[i][idx[t]] = np.eye(m)
        S_r[i][np.ix_(idx[r], idx[r])] = _psd_sqrt(Q_rr - gain @ Q_rt.T)
        loop_index.append(idx[r])
        deriv[i][:, idx] = loop.derivative_rows
        controls[i][:, idx] = loop.control_rows
        deflections[i][:, idx] = loop.deflection_rows
    return DiscreteLoops(Phi=Phi, S_t=S_t, H=H, S_r=S_r, deriv=deriv, controls=controls,
                         deflections=deflections, ceti_index=ceti_index, dt_s=float(dt_s),
                         names=tuple(loop.name for loop in loops), loop_index=tuple(loop_index))


def _padded_index(loop, n):
    """Where the states of ``loop`` go in the padded vector: plant+controller first, CETI last."""
    body = np.arange(loop.n - loop.n_ceti)
    return np.concatenate([body, np.arange(n - loop.n_ceti, n)])


@njit(cache=True, nogil=True)
def _recursion_kernel(Phi, x0, W, out):
    """``X[b, k+1] = Phi[b] X[b, k] + W[b, k]`` over a chunk, stream by stream."""
    B, T, n = W.shape
    for b in range(B):
        x = x0[b].copy()
        for k in range(T):
            y = W[b, k].copy()
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += Phi[b, i, j] * x[j]
                y[i] += acc
            x = y
            out[b, k] = x


def propagate(Phi, x0, W):
    """States after each step of ``X_k+1 = Phi X_k + W_k``: (B, T, n) for W (B, T, n).

    ``Phi`` (B, n, n) per batch element, ``x0`` (B, n).  Compiled (numba) time recursion; a
    batch's streams run on every core (the kernel releases the GIL; each stream's bits are
    the same however they are split).
    """
    Phi, x0, W = (np.ascontiguousarray(a, dtype=float) for a in (Phi, x0, W))
    out = np.empty_like(W)
    batch_in_threads(lambda lo, hi: _recursion_kernel(Phi[lo:hi], x0[lo:hi], W[lo:hi],
                                                      out[lo:hi]), W.shape[0])
    return out


@dataclass
class TurbulenceRun:
    """Result of :func:`simulate_fmss`: arrays with leading axes (designs, seeds)."""

    names: tuple
    seeds: tuple
    dt_s: float
    duration_s: float
    fmss_final: np.ndarray
    fmss_time: np.ndarray
    fmss_trace: np.ndarray
    rms: dict
    runtime_s: float
    fmss_linear_final: np.ndarray = None
    seat_names: tuple = ()
    seat_fmss_final: np.ndarray = None
    """(designs, seeds, seats) nonlinear FMSS at the end, seat by seat (``cabin``)."""
    seat_fmss_linear_final: np.ndarray = None
    seat_fmss_gyro_final: np.ndarray = None
    """The same with omega_dot from the gyro differentiator instead of the plant's states."""
    seat_msi_in1_final: np.ndarray = None
    """(designs, seeds, seats) IN1's MSI (%) at the end, seat by seat (``cabin`` and ``in1``)."""
    msi_in1_final: np.ndarray = None
    """IN1's MSI (%) at the end, (designs, seeds), when run with ``in1=True``."""
    msi_in1_trace: np.ndarray = None
    """IN1's MSI (%) every ``trace_every_s`` (designs, seeds, N), same times as ``fmss_time``."""


def simulate_fmss(designs, ceti, duration_s=DEFAULT_DURATION_S, seeds=(0, 1, 2, 3),
                  dt_s=DEFAULT_DT_S, chunk_s=60.0, linear=False, trace_every_s=10.0,
                  progress=None, unmodelled=None, cabin=None, gyro_derivative=False,
                  in1=False):
    """Closed-loop CETI simulation of every design for every seed, then the nonlinear FMSS.

    Parameters
    ----------
    designs : list of ACAHDesign
    ceti : CETIModel
    duration_s, dt_s : float
        Exposure and sample interval, s.
    seeds : sequence of int
        One turbulence realisation per seed, the same for every design (paired comparison).
    chunk_s : float
        Length of the chunks streamed through the plant and the kinetosis model, s.
    linear : bool
        Also run the lead's LinearSVC on the same inputs.
    in1 : bool
        Also run the published IN1 model (MSI %) on the same motion (issue 10).
    progress : callable, optional
        Called with the number of simulated seconds after every chunk.
    unmodelled : UnmodelledDynamics, optional
        Actuator and delay in every loop (:func:`closed_loop`); the designs are not re-tuned.
    cabin : :class:`kinetosis_ros.models.cabin.Cabin`, optional
        Also score every seat (positions from base_link's origin, the CG of the plant's states),
        one batch per model; the angular acceleration is exact (the states' derivatives).
    gyro_derivative : bool
        With ``cabin``: also score the seats with the angular acceleration estimated from the
        rates by :class:`~kinetosis_ros.models.cabin.GyroDerivative` (what IMU data get), to
        measure what the filter changes.

    Returns
    -------
    TurbulenceRun
    """
    from kinetosis_ros.models.frames import head_inputs_from_body_states
    from kinetosis_ros.models.svc_nonlinear import NonlinearSVC

    if not (duration_s > 0 and dt_s > 0 and chunk_s > 0):
        raise InputError("duration, dt and chunk length must be positive")
    seeds = tuple(int(s) for s in seeds)
    if not seeds:
        raise InputError("need at least one seed")
    t0 = time.perf_counter()
    loops = [closed_loop(d, ceti, unmodelled) for d in designs]
    for loop in loops:
        if np.any(loop.poles().real >= 0):
            extra = "" if unmodelled is None else (
                f" with {unmodelled.to_dict()} (see `kinetosis design --delay ... "
                f"--actuator-bandwidth ...` for its margins)")
            raise InputError(f"design {loop.name}: the closed loop is unstable{extra}")
    disc = discretize(loops, dt_s)
    D, S, n = len(designs), len(seeds), disc.Phi.shape[-1]
    n_steps = int(round(duration_s / dt_s))
    chunk = max(1, int(round(chunk_s / dt_s)))
    streams = NoiseStreams.for_study(seeds, disc.names)
    Phi = np.repeat(disc.Phi, S, axis=0)
    x = np.zeros((D * S, n))  # the turbulence starts at t = 0 from trim
    models = {"nonlinear": NonlinearSVC()}
    if linear:
        from kinetosis_ros.models.svc_linear import LinearSVC

        models["linear"] = LinearSVC()
    if in1:
        from kinetosis_ros.models.svc_in1 import IN1SVC

        models["in1"] = IN1SVC()
    svc_state = {k: None for k in models}
    # Seats: every model of the CG, one seat batch each (IN1 too, with in1=True).
    seats = _SeatRuns(cabin, models, dt_s, gyro_derivative) if cabin is not None else None
    every = max(1, int(round(trace_every_s / dt_s)))
    traces = {k: [] for k in models}
    sums = {"phi": 0.0, "theta": 0.0, "w": 0.0, "u_pct": 0.0, "conflict": 0.0,
            "deflection": 0.0}
    defl_rows = disc.deflections[:, None].swapaxes(-1, -2)
    fmss_last = {}
    done = 0
    sample0 = np.zeros((D * S, 1, N_PLANT))
    while done < n_steps:
        T = min(chunk, n_steps - done)
        W = noise_chunk(disc, streams, T)
        X = propagate(Phi, x, W)
        x = X[:, -1]
        X = X.reshape(D, S, T, n)
        states = X[..., :N_PLANT]
        # (D, S, T, n) @ (D, 1, n, k): batched BLAS, ~8x faster here than the same einsum
        derivs = np.matmul(X, disc.deriv[:, None].swapaxes(-1, -2))
        controls = np.matmul(X, disc.controls[:, None].swapaxes(-1, -2))
        if done == 0:  # prepend the trim sample at t = 0
            states = np.concatenate([sample0.reshape(D, S, 1, N_PLANT), states], axis=2)
            derivs = np.concatenate([sample0.reshape(D, S, 1, N_PLANT), derivs], axis=2)
        inputs = head_inputs_from_body_states(states, derivs)
        if seats is not None:
            seats.update(inputs, derivs)
        for key, model in models.items():
            res = model.simulate(inputs, dt_s, state=svc_state[key])
            svc_state[key] = res.state
            fmss_last[key] = res.score[..., -1]      # FMSS, or MSI % for IN1
            start = (-(done + 1)) % every if done else 0  # global sample index % every == 0
            traces[key].append(res.score[..., start::every])
            if key == "nonlinear":
                sums["conflict"] += np.sum(np.sum(res.conflict_head**2, axis=-1), axis=-1)
        sums["phi"] += np.sum(states[..., 6] ** 2, axis=-1)
        sums["theta"] += np.sum(states[..., 7] ** 2, axis=-1)
        sums["w"] += np.sum(states[..., 2] ** 2, axis=-1)
        sums["u_pct"] += np.sum(np.sum(controls**2, axis=-1), axis=-1)
        sums["deflection"] += np.sum(np.matmul(X, defl_rows) ** 2, axis=-2)
        done += T
        if progress is not None:
            progress(T * dt_s)
    n_samples = n_steps + 1
    rms = {
        "phi_deg": np.degrees(np.sqrt(sums["phi"] / n_samples)),
        "theta_deg": np.degrees(np.sqrt(sums["theta"] / n_samples)),
        "w_mps": np.sqrt(sums["w"] / n_samples),
        "controls_pct": np.sqrt(sums["u_pct"] / n_steps),
        "conflict_mps2": np.sqrt(sums["conflict"] / n_samples),
        "deflection_pct": np.sqrt(sums["deflection"] / n_steps),   # (D, S, 4) per control
    }
    trace = np.concatenate(traces["nonlinear"], axis=-1)
    return TurbulenceRun(
        names=disc.names, seeds=seeds, dt_s=dt_s, duration_s=n_steps * dt_s,
        fmss_final=fmss_last["nonlinear"], fmss_time=np.arange(trace.shape[-1]) * every * dt_s,
        fmss_trace=trace, rms=rms, runtime_s=time.perf_counter() - t0,
        fmss_linear_final=fmss_last.get("linear"),
        msi_in1_final=fmss_last.get("in1"),
        msi_in1_trace=np.concatenate(traces["in1"], axis=-1) if in1 else None,
        **(seats.results() if seats is not None else {}),
    )


class _SeatRuns:
    """The seats of a cabin in a study: inputs (D, S, T, 3) -> seats (D, S, P, T, 3), one batch
    per model, exact angular acceleration from the plant's state derivatives."""

    def __init__(self, cabin, models, dt_s, gyro_derivative):
        from kinetosis_ros.models.cabin import GyroDerivative

        self.cabin = cabin
        self.r_rel_m = cabin.offsets_from((0.0, 0.0, 0.0))   # base_link origin = CG
        self.dt_s = dt_s
        self.models = {key: type(model)(model.params) for key, model in models.items()}
        if gyro_derivative:
            self.models["gyro"] = type(models["nonlinear"])(models["nonlinear"].params)
        self.derivative = GyroDerivative(dt_s) if gyro_derivative else None
        self.state = {key: None for key in self.models}
        self.last = {}

    def update(self, inputs, state_derivatives):
        from kinetosis_ros.models.cabin import omega_dot_head_from_state_derivatives, seat_inputs

        exact = seat_inputs(inputs, omega_dot_head_from_state_derivatives(state_derivatives),
                            self.r_rel_m)
        for key, model in self.models.items():
            seat = exact if key != "gyro" else seat_inputs(
                inputs, self.derivative(inputs.omega_head), self.r_rel_m)
            res = model.simulate(seat, self.dt_s, state=self.state[key])
            self.state[key] = res.state
            self.last[key] = res.score[..., -1]

    def results(self):
        return {"seat_names": self.cabin.names, "seat_fmss_final": self.last["nonlinear"],
                "seat_fmss_linear_final": self.last.get("linear"),
                "seat_fmss_gyro_final": self.last.get("gyro"),
                "seat_msi_in1_final": self.last.get("in1")}


GUST_STREAM, LOOP_STREAM = 0, 1
"""Stream kinds in the generators' seed sequences ``[seed, kind, ...]``."""


def gust_generator(seed):
    """The CETI gust stream of a seed: shared by every design (the paired comparison) and by
    the ROS plant_sim (``flight.sampled.StudyTurbulence``)."""
    return np.random.default_rng([int(seed), GUST_STREAM])


def loop_generator(seed, design_name):
    """The stream of one design's conditional loop noise for a seed, keyed by the design's name
    so that a run does not depend on which other designs share its batch."""
    return np.random.default_rng([int(seed), LOOP_STREAM, zlib.crc32(str(design_name).encode())])


@dataclass
class NoiseStreams:
    """The random streams of a batch: ``gust[s]`` per seed, ``loop[d][s]`` per design and seed."""

    gust: list
    loop: list

    @classmethod
    def for_study(cls, seeds, names):
        return cls(gust=[gust_generator(s) for s in seeds],
                   loop=[[loop_generator(s, name) for s in seeds] for name in names])


def gust_increments(S_t, rng, T):
    """T gust-filter noise increments (T, m) of the exact discretisation, from ``rng``."""
    return rng.standard_normal((T, S_t.shape[0])) @ S_t.T


def noise_chunk(disc, streams, T):
    """Noise increments (D*S, T, n) for T steps: shared CETI part, conditional rest.

    ``W[..., disc.ceti_index]`` are the CETI gust increments, identical for every design (one
    stream per seed); the rest is each design's conditional noise given them, from its own
    stream (:class:`NoiseStreams`).
    """
    D, n = disc.Phi.shape[0], disc.Phi.shape[-1]
    S = len(streams.gust)
    w_t = np.stack([gust_increments(disc.S_t, rng, T) for rng in streams.gust])  # (S, T, m)
    W = np.matmul(w_t[None], disc.H[:, None].swapaxes(-1, -2))                    # (D, S, T, n)
    for d, index in enumerate(disc.loop_index):
        root = disc.S_r[d][np.ix_(index, index)]
        xi = np.stack([rng.standard_normal((T, index.size)) for rng in streams.loop[d]])
        W[d][..., index] += xi @ root.T
    return W.reshape(D * S, T, n)


def reduction_pct(baseline, value):
    """Reduction of ``value`` against ``baseline`` in % (positive = lower FMSS)."""
    return 100.0 * (1.0 - np.asarray(value) / np.asarray(baseline))


def summarize(run, designs):
    """Per design: mean/std of the final FMSS over the seeds and the rms diagnostics."""
    out = {}
    for i, (name, design) in enumerate(zip(run.names, designs)):
        f = run.fmss_final[i]
        entry = {
            "fmss_final_mean": float(np.mean(f)),
            "fmss_final_std": float(np.std(f, ddof=1)) if f.size > 1 else 0.0,
            "fmss_final_per_seed": [float(v) for v in f],
            "drb_roll": float(design.targets_rad_s["roll"]),
            "drb_pitch": float(design.targets_rad_s["pitch"]),
            "rms_phi_deg": float(np.mean(run.rms["phi_deg"][i])),
            "rms_theta_deg": float(np.mean(run.rms["theta_deg"][i])),
            "rms_conflict_mps2": float(np.mean(run.rms["conflict_mps2"][i])),
            "rms_controls_pct": float(np.mean(run.rms["controls_pct"][i])),
        }
        if run.fmss_linear_final is not None:
            entry["fmss_linear_final_mean"] = float(np.mean(run.fmss_linear_final[i]))
        if run.msi_in1_final is not None:
            m = run.msi_in1_final[i]
            entry["msi_in1_final_mean_pct"] = float(np.mean(m))
            entry["msi_in1_final_std_pct"] = float(np.std(m, ddof=1)) if m.size > 1 else 0.0
            entry["msi_in1_final_per_seed_pct"] = [float(v) for v in m]
        out[name] = entry
    return out


def paired_reductions(run, baseline_index=0):
    """Reduction of each design's final FMSS against the baseline, per seed (paired), in %."""
    base = run.fmss_final[baseline_index]
    return {name: reduction_pct(base, run.fmss_final[i]) for i, name in enumerate(run.names)}
