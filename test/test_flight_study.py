"""Closed-loop study: Eq. 11 assembly, exact discretisation, shared turbulence, short FMSS runs."""
import numpy as np
import pytest
import scipy.linalg

from kinetosis_ros.contract import AXES, PRESET_NAMES
from kinetosis_ros.errors import InputError
from kinetosis_ros.flight import acah, study
from kinetosis_ros.flight.design import design_preset
from kinetosis_ros.flight.turbulence import ceti_table


@pytest.fixture(scope="module")
def designs():
    return [design_preset(name) for name in PRESET_NAMES]


@pytest.fixture(scope="module")
def ceti(designs):
    return ceti_table(designs[0].plant, "medium")


def test_van_loan_matches_the_scalar_ornstein_uhlenbeck_process():
    a, K, dt = 0.7, 1.3, 0.05
    Phi, Q = study.van_loan(np.array([[-a]]), np.array([[K]]), dt)
    assert Phi[0, 0] == pytest.approx(np.exp(-a * dt), rel=1e-12)
    assert Q[0, 0] == pytest.approx(K**2 * (1 - np.exp(-2 * a * dt)) / (2 * a), rel=1e-9)


def test_closed_loop_is_eq_11_y_equals_s_g_dec_u_d(designs, ceti):
    # a disturbance d at the plant input reaches y = (w, phi, theta, psi) as S_i G_i (B* d)_i
    design = designs[1]
    loop = study.closed_loop(design, ceti)
    plant, dec = design.plant, design.decoupling
    Bd = np.zeros((loop.n, 4))
    Bd[:9] = plant.B
    Cy = np.zeros((4, loop.n))
    Cy[:, :9] = dec.C
    for w in (0.3, 1.0, 4.0):
        H = Cy @ np.linalg.solve(1j * w * np.eye(loop.n) - loop.F, Bd)
        for i, axis in enumerate(AXES):
            G = acah.plant_response(design.channel_poles(axis), w)[()]
            L = acah.controller_response(design.gains[axis], w) * G
            np.testing.assert_allclose(H[i], G / (1 + L) * dec.B_star[i], rtol=1e-8, atol=1e-12)


def test_discretisation_preserves_the_stationary_covariance(designs, ceti):
    loop = study.closed_loop(designs[0], ceti)
    P_c = scipy.linalg.solve_continuous_lyapunov(loop.F, -loop.G @ loop.G.T)
    Phi, Q = study.van_loan(loop.F, loop.G, 0.05)
    P_d = scipy.linalg.solve_discrete_lyapunov(Phi, Q)
    np.testing.assert_allclose(P_d, P_c, rtol=1e-6, atol=1e-9 * np.abs(P_c).max())


def test_shared_turbulence_noise_is_exactly_q_d_per_design(designs, ceti):
    loops = [study.closed_loop(d, ceti) for d in designs]
    disc = study.discretize(loops, 0.05)
    for i, loop in enumerate(loops):
        _, Q = study.van_loan(loop.F, loop.G, 0.05)
        idx = study._padded_index(loop, disc.Phi.shape[-1])
        cov = disc.H[i] @ disc.S_t @ disc.S_t.T @ disc.H[i].T + disc.S_r[i] @ disc.S_r[i].T
        np.testing.assert_allclose(cov[np.ix_(idx, idx)], Q, rtol=1e-7, atol=1e-12 * np.abs(Q).max())
    W = study.noise_chunk(disc, study.NoiseStreams.for_study([0], disc.names), 50).reshape(3, 50, -1)
    ci = disc.ceti_index
    np.testing.assert_array_equal(W[0][:, ci], W[2][:, ci])  # same gusts for every design


def test_compiled_recursion_equals_a_plain_loop():
    rng = np.random.default_rng(4)
    Phi = rng.normal(scale=0.3, size=(2, 5, 5))
    x0 = rng.normal(size=(2, 5))
    W = rng.normal(size=(2, 7, 5))
    out = study.propagate(Phi, x0, W)
    ref = np.empty_like(W)
    for b in range(2):
        x = x0[b]
        for k in range(7):
            x = Phi[b] @ x + W[b, k]
            ref[b, k] = x
    np.testing.assert_allclose(out, ref, rtol=1e-12)


def test_simulated_attitude_variance_matches_the_lyapunov_prediction(designs, ceti):
    # 2 x 300 s of the ads33 loop: sample variance of phi within 25 % of the exact stationary value
    run_design = designs[:1]
    loop = study.closed_loop(run_design[0], ceti)
    P = scipy.linalg.solve_continuous_lyapunov(loop.F, -loop.G @ loop.G.T)
    disc = study.discretize([loop], 0.05)
    streams = study.NoiseStreams.for_study((11, 12), disc.names)
    x = np.zeros((2, disc.Phi.shape[-1]))
    x[:] = np.linalg.cholesky(P + 1e-15 * np.eye(P.shape[0])) @ np.random.default_rng(5).normal(size=P.shape[0])
    X = study.propagate(np.repeat(disc.Phi, 2, axis=0), x, study.noise_chunk(disc, streams, 6000))
    phi = X[..., 6]
    assert phi.var() == pytest.approx(P[6, 6], rel=0.25)


def test_short_study_ranks_presets_and_stays_in_the_fmss_range(designs, ceti):
    run = study.simulate_fmss(designs, ceti, duration_s=120.0, seeds=(0, 1), chunk_s=50.0)
    assert run.fmss_final.shape == (3, 2)
    assert np.all((run.fmss_final >= 0) & (run.fmss_final <= 20))
    mean = run.fmss_final.mean(axis=1)
    assert mean[0] > mean[1] > mean[2]
    # the pitch attitude falls with the pitch DRB (0.5 -> 1.58 -> 4.42 rad/s)
    theta = run.rms["theta_deg"].mean(axis=1)
    assert theta[0] > theta[1] > theta[2]
    assert run.fmss_time[-1] == pytest.approx(120.0)
    assert run.fmss_trace.shape[-1] == run.fmss_time.size


def test_chunks_continue_the_state_exactly():
    # the study streams time in chunks: state carry-over must make the split invisible
    rng = np.random.default_rng(8)
    Phi = np.repeat(np.diag([0.9, 0.5, -0.3])[None], 2, axis=0)
    x0 = rng.normal(size=(2, 3))
    W = rng.normal(size=(2, 40, 3))
    whole = study.propagate(Phi, x0, W)
    first = study.propagate(Phi, x0, W[:, :13])
    second = study.propagate(Phi, first[:, -1], W[:, 13:])
    np.testing.assert_allclose(np.concatenate([first, second], axis=1), whole, rtol=1e-14)


def test_same_seed_same_result(designs, ceti):
    a = study.simulate_fmss(designs[:1], ceti, duration_s=30.0, seeds=(3,))
    b = study.simulate_fmss(designs[:1], ceti, duration_s=30.0, seeds=(3,))
    np.testing.assert_array_equal(a.fmss_final, b.fmss_final)
    c = study.simulate_fmss(designs[:1], ceti, duration_s=30.0, seeds=(4,))
    assert c.fmss_final[0, 0] != a.fmss_final[0, 0]


def test_bad_study_arguments_are_input_errors(designs, ceti):
    with pytest.raises(InputError, match="positive"):
        study.simulate_fmss(designs, ceti, duration_s=-1.0)
    with pytest.raises(InputError, match="seed"):
        study.simulate_fmss(designs, ceti, duration_s=10.0, seeds=())


def test_a_run_depends_on_seed_and_design_only_not_on_batch_or_chunks(designs, ceti):
    """Reproducible numbers: a design's FMSS for a seed is the same alone, in a batch with the
    other presets (whose padded state is larger) and with other chunk lengths; the gusts are the
    same for every design, the loop noise differs between seeds."""
    kw = dict(duration_s=90.0, dt_s=0.05)
    batch = study.simulate_fmss(designs, ceti, seeds=(3, 4), **kw)
    for d, design in enumerate(designs):
        alone = study.simulate_fmss([design], ceti, seeds=(4,), chunk_s=7.0, **kw)
        # equal up to BLAS summation order over the padded state (other seeds differ by ~1e-2)
        np.testing.assert_allclose(alone.fmss_final[0, 0], batch.fmss_final[d, 1], rtol=1e-10)
        for key in ("phi_deg", "w_mps", "conflict_mps2"):
            np.testing.assert_allclose(alone.rms[key][0, 0], batch.rms[key][d, 1], rtol=1e-10)
    assert abs(batch.fmss_final[0, 0] - batch.fmss_final[0, 1]) > 1e-6   # seeds differ


def test_plant_sim_turbulence_is_the_study_gust_stream(designs, ceti):
    """flight.sampled.StudyTurbulence (the ROS plant's gusts) = the study's CETI states mapped to
    the plant input, for a seed, sample by sample."""
    from kinetosis_ros.flight.sampled import StudyTurbulence

    dt, T, seed = 0.05, 400, 2
    disc = study.discretize([study.closed_loop(d, ceti) for d in designs], dt)
    streams = study.NoiseStreams.for_study([seed], disc.names)
    X = study.propagate(disc.Phi, np.zeros((3, disc.Phi.shape[-1])), study.noise_chunk(disc, streams, T))
    gusts = X[:, :, disc.ceti_index] @ ceti.state_space()[2].T        # d_k, k = 1..T (3, T, 4)
    turbulence = StudyTurbulence(designs[0].plant, "medium", dt, seed, chunk_s=3.0)
    ours = []
    for _ in range(T + 1):
        ours.append(turbulence.peek())
        turbulence.advance()
    ours = np.array(ours)
    np.testing.assert_array_equal(ours[0], 0.0)                        # trim at t = 0
    for d in range(3):
        np.testing.assert_allclose(ours[1:], gusts[d], rtol=1e-10, atol=1e-14)


def test_van_loan_stays_exact_for_stiff_modes():
    """A 1e5 rad/s mode (a Pade delay of a few ms) at dt 0.05 s: e^(-F dt) would overflow in
    one block exponential; the sub-step doubling gives the analytic OU values."""
    for a in (1e5, 3e3, 0.01):
        K, dt = 2.0, 0.05
        Phi, Q = study.van_loan(np.array([[-a]]), np.array([[K]]), dt)
        assert Phi[0, 0] == pytest.approx(np.exp(-a * dt), rel=1e-9, abs=1e-300)
        assert Q[0, 0] == pytest.approx(K * K / (2 * a) * (1 - np.exp(-2 * a * dt)), rel=1e-9)


def test_actuator_and_delay_in_the_study_loop(designs, ceti):
    """No extra dynamics = the nominal loop exactly; near-ideal ones (2000 rad/s, 0.1 ms) =
    nominal FMSS within 1 % (the same gusts; the loop's conditional noise has more states, so
    its draws differ); a delay beyond the aggressive loop's tolerance is refused."""
    from kinetosis_ros.flight.acah import UnmodelledDynamics

    nominal = study.closed_loop(designs[2], ceti)
    same = study.closed_loop(designs[2], ceti, UnmodelledDynamics())
    np.testing.assert_array_equal(nominal.F, same.F)
    np.testing.assert_array_equal(nominal.control_rows, same.control_rows)
    fast = UnmodelledDynamics(actuator_bandwidth_rad_s=2000.0, delay_s=1e-4)
    assert study.closed_loop(designs[2], ceti, fast).n == nominal.n + 4 * (2 + 6)
    kw = dict(duration_s=1200.0, seeds=(1,))
    ref = study.simulate_fmss(designs, ceti, **kw).fmss_final
    near = study.simulate_fmss(designs, ceti, unmodelled=fast, **kw).fmss_final
    np.testing.assert_allclose(near, ref, rtol=1e-2)
    slow = UnmodelledDynamics(actuator_bandwidth_rad_s=40.0, delay_s=0.05)
    assert np.all(study.simulate_fmss(designs, ceti, unmodelled=slow, **kw).fmss_final > ref)
    with pytest.raises(InputError, match="aggressive: the closed loop is unstable with"):
        study.simulate_fmss(designs, ceti, unmodelled=UnmodelledDynamics(
            actuator_bandwidth_rad_s=40.0, delay_s=0.1), **kw)


def test_in1_runs_beside_the_paper_model_independent_of_the_chunking(designs, ceti):
    # Issue 10: IN1 beside the paper's model in the study; its MSI must not depend on the
    # chunking, and running it must not change the paper's model.
    kw = dict(duration_s=60.0, dt_s=0.05, seeds=(2,), in1=True)
    a = study.simulate_fmss(designs[:1], ceti, chunk_s=60.0, **kw)
    b = study.simulate_fmss(designs[:1], ceti, chunk_s=7.0, **kw)
    np.testing.assert_allclose(a.msi_in1_final, b.msi_in1_final, rtol=1e-10)
    np.testing.assert_allclose(a.fmss_final, b.fmss_final, rtol=1e-10)
    assert a.msi_in1_final.shape == (1, 1) and a.msi_in1_trace.shape == a.fmss_trace.shape
    assert a.msi_in1_final[0, 0] > 0
    # The paper's model is unchanged by also running IN1.
    plain = study.simulate_fmss(designs[:1], ceti, chunk_s=60.0, duration_s=60.0, dt_s=0.05, seeds=(2,))
    np.testing.assert_array_equal(plain.fmss_final, a.fmss_final)
    assert plain.msi_in1_final is None
    summary = study.summarize(a, designs[:1])[designs[0].name]
    assert summary["msi_in1_final_mean_pct"] == pytest.approx(a.msi_in1_final[0, 0])
