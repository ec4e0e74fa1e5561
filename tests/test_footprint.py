"""Body-footprint geometry: wall clearance against hand-computed poses, the metrics, the runner."""

import math

import casadi as ca
import numpy as np
import pytest

import corridor_env  # noqa: F401
from corridor_env.env import CorridorTrackingEnv
from corridor_env.footprint import (
    AisleClearance,
    aisle_offset,
    body_points,
    circle_wall_clearance,
    polyline_signed_distance,
    straight_wall_clearance,
)
from corridor_env.geometry import lateral_error
from corridor_env.metrics import BODY_METRIC_KEYS, compute_metrics
from corridor_env.params import RobotParams
from corridor_env.paths import CirclePath, CurvaturePath, LinePath

P = RobotParams()  # 1.2 m long, 1.0 m wide, aisle 1.2 m: walls at ±0.6 m


def test_corners_of_a_rotated_body():
    pts = body_points(1.0, 2.0, math.pi / 2, 1.2, 1.0, math.cos, math.sin)
    # heading +y: front-left corner is at (x - 0.5, y + 0.6)
    assert np.allclose(pts, [(0.5, 2.6), (1.5, 2.6), (1.5, 1.4), (0.5, 1.4)])
    # the renderer draws the same body (one definition, corridor_env.footprint)
    from corridor_env.render import body_corners

    assert np.allclose(body_corners(np.array([1.0, 2.0, math.pi / 2, 0.0, 0.0]), 1.2, 1.0), pts)


@pytest.mark.parametrize("e_lat, e_psi, expected", [
    (0.0, 0.0, 0.6 - 0.5),                                            # aligned, centred: 0.10 m
    (0.05, 0.0, 0.6 - 0.55),                                          # at d_safe: the margin is left
    (-0.08, 0.0, 0.6 - 0.58),
    (0.05, 0.1, 0.6 - (0.05 + 0.6 * math.sin(0.1) + 0.5 * math.cos(0.1))),   # through the wall
    (0.0, -0.2, 0.6 - (0.6 * math.sin(0.2) + 0.5 * math.cos(0.2))),
])
@pytest.mark.parametrize("angle", [0.0, math.pi / 4])
def test_straight_aisle_clearance_hand_computed(e_lat, e_psi, expected, angle):
    env = CorridorTrackingEnv("recovery_line", angle=angle)
    _, info = env.reset(options={"initial_lateral_error": e_lat, "initial_heading_error": e_psi})
    assert info["wall_clearance"] == pytest.approx(expected, abs=1e-12)
    assert info["body_collision"] == (expected < 0)
    ref = info["reference"]
    assert straight_wall_clearance(info["state"], ref[:2], ref[2], P) == pytest.approx(expected, abs=1e-12)


def test_centre_inside_corridor_but_body_through_wall():
    env = CorridorTrackingEnv("recovery_line")
    _, info = env.reset(options={"initial_lateral_error": 0.04, "initial_heading_error": 0.12})
    assert not info["violation"] and not info["collision"]
    assert info["body_collision"] and info["wall_clearance"] < 0


def test_circular_aisle_clearance_hand_computed():
    R = 2.0
    c = CirclePath(radius=R, angular_rate=0.2)
    ev = c.evaluate(np.array([3.0]))[0]
    n = np.array([-math.sin(ev[2]), math.cos(ev[2])])   # left normal: towards the centre
    on_path = np.array([ev[0], ev[1], ev[2], 0.4, 0.2])
    # aligned on the path: the outer corners reach sqrt((R + 0.5)^2 + 0.6^2)
    assert circle_wall_clearance(on_path, (0, 0), R, P) == pytest.approx(R + 0.6 - math.hypot(R + 0.5, 0.6))
    # 0.08 m towards the centre: the inner edge's midpoint (not a corner) is nearest the inner wall
    inward = on_path.copy()
    inward[:2] += 0.08 * n
    assert circle_wall_clearance(inward, (0, 0), R, P) == pytest.approx((R - 0.08 - 0.5) - (R - 0.6))
    # the general tube on a curvature-parameterised arc agrees with the closed form
    arc = CurvaturePath(segments=((20.0, 1 / R, 1 / R),), speed=0.4, x0=R, y0=0.0, heading0=math.pi / 2)
    tube = AisleClearance(arc, P)
    for X in (on_path, inward):
        e_lat = float(lateral_error(X[0] - ev[0], X[1] - ev[1], ev[2]))
        assert tube.clearance(X, 3.0, 0.4, 0.0, e_lat) == pytest.approx(
            circle_wall_clearance(X, (0, 0), R, P), abs=5e-4)


def test_tube_equals_straight_walls_on_a_line():
    line = LinePath(speed=0.5, angle=0.3)
    tube_path = CurvaturePath(segments=((50.0, 0.0, 0.0),), speed=0.5, heading0=0.3)
    tube = AisleClearance(tube_path, P)
    rng = np.random.default_rng(0)
    for _ in range(20):
        t = rng.uniform(0, 10)
        ref = line.evaluate(np.array([t]))[0]
        e, psi, lon = rng.uniform(-0.1, 0.1), rng.uniform(-0.3, 0.3), rng.uniform(-0.2, 0.2)
        X = np.array([ref[0] - e * math.sin(0.3) + lon * math.cos(0.3),
                      ref[1] + e * math.cos(0.3) + lon * math.sin(0.3), 0.3 + psi, 0.5, 0.0])
        assert tube.clearance(X, t, 0.5, lon, e) == pytest.approx(
            straight_wall_clearance(X, ref[:2], 0.3, P), abs=1e-9)


def test_polyline_signed_distance_sign_and_value():
    poly = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    d = polyline_signed_distance(np.array([[0.5, 0.3], [1.5, -0.2], [2.5, 0.4]]), poly)
    assert np.allclose(d, [0.3, -0.2, math.hypot(0.5, 0.4)])


def test_aisle_offset_lines_arcs_and_casadi():
    # kappa = 0: the lateral error [2.7]
    assert aisle_offset(0.3, 0.2, 0.5, 0.0) == pytest.approx(lateral_error(0.3, 0.2, 0.5))
    # on an arc of radius 2 (left turn, heading 0 at the origin, centre (0, 2)):
    # a point at distance d from the centre is offset 2 - d (left positive)
    for px, py in [(0.5, 0.1), (-0.4, -0.3), (0.0, 0.6)]:
        d = math.hypot(px, py - 2.0)
        assert aisle_offset(px, py, 0.0, 0.5) == pytest.approx(2.0 - d, abs=1e-12)
        assert aisle_offset(px, -py, 0.0, -0.5) == pytest.approx(-(2.0 - d), abs=1e-12)
    x = ca.SX.sym("x", 4)
    f = ca.Function("f", [x], [aisle_offset(x[0], x[1], x[2], x[3], ca.cos, ca.sin, ca.sqrt)])
    assert float(f([0.5, 0.1, 0.0, 0.5])) == pytest.approx(2.0 - math.hypot(0.5, 1.9))


def test_body_metrics():
    lat = np.zeros(5)
    m = compute_metrics(lat, lat, lat, 0.05, 0.05, wall_clearance=[0.1, 0.02, -0.01, -0.03, 0.05])
    assert m["clearance_min"] == pytest.approx(-0.03)
    assert m["body_collision_pct"] == pytest.approx(40.0)
    assert set(BODY_METRIC_KEYS) <= set(m)
    assert "clearance_min" not in compute_metrics(lat, lat, lat, 0.05, 0.05)
    with pytest.raises(ValueError, match="wall_clearance"):
        compute_metrics(lat, lat, lat, 0.05, 0.05, wall_clearance=[0.1])


def test_runner_reports_body_metrics():
    from corridor_env.runner import run_episode

    class Zero:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            return np.zeros(2), state

    env = CorridorTrackingEnv("recovery_line", n_samples=30, initial_heading_error=0.1)
    res = run_episode(env, Zero(), seed=0)
    assert res.log.wall_clearance.shape == (30,)
    assert res.metrics["clearance_min"] == pytest.approx(res.log.wall_clearance.min())
    assert res.metrics["body_collision_pct"] == pytest.approx(
        100 * np.mean(res.log.wall_clearance < 0))


def test_footprint_variant_keeps_the_body_in_where_improved_swings_a_corner_out():
    """Recovery on the circle (start 0.10 m off = P.wall_clearance: the aligned body touches the
    wall): the improved variant's heading swing carries a corner through the wall while its centre
    stays off the wall; the footprint variant, constraining the corners, keeps the body in.

    Every threshold is geometric: the centre within ``P.wall_clearance``; the body through a wall
    (clearance < 0); at the deepest step, the same centre with the body aligned to the circle's
    tangent is clear (exact circular-wall clearance >= 0), so the heading, not the centre, puts
    the corner out. The footprint variant's corner rows are soft and smoothed by
    ``FOOTPRINT_SMOOTHING`` (1 mm), which is the tolerance below zero allowed for it (the start
    pose has clearance exactly 0)."""
    from controllers import NMPCPolicy
    from controllers.nlp import FOOTPRINT_SMOOTHING
    from controllers.nmpc_settings import settings_from_env
    from corridor_env.costs import SIMULATION
    from corridor_env.runner import run_episode

    env = CorridorTrackingEnv("recovery_circle", n_samples=120)
    assert settings_from_env(env, "footprint").penalty == SIMULATION.penalty("improved")
    res = {v: run_episode(env, NMPCPolicy.from_env(env, variant=v), seed=0)
           for v in ("improved", "footprint")}
    imp, fp = res["improved"], res["footprint"]
    assert np.max(np.abs(imp.log.e_lat)) <= P.wall_clearance + 1e-9      # the centre never hits a wall
    assert imp.metrics["clearance_min"] < 0 and imp.metrics["body_collision_pct"] > 0  # the body does
    path = env.path
    k = int(np.argmin(imp.log.wall_clearance))
    X = imp.log.state[k].copy()
    assert circle_wall_clearance(X, (path.cx, path.cy), path.radius, P) == pytest.approx(
        imp.metrics["clearance_min"])
    X[2] = math.atan2(X[1] - path.cy, X[0] - path.cx) + math.copysign(math.pi / 2, path.angular_rate)
    assert circle_wall_clearance(X, (path.cx, path.cy), path.radius, P) >= 0   # aligned: clear
    assert fp.metrics["clearance_min"] >= -FOOTPRINT_SMOOTHING
    assert all(i["success"] for i in fp.log.policy_info)


def test_improved_footprint_keeps_the_body_in_and_the_centre_on_the_path():
    """A start with a corner 9 mm through the wall, heading back in. ``improved`` swings the rear
    corner further out; ``footprint`` keeps the body in but its centre never returns within
    d_safe; ``improved_footprint`` has the body through only at k = 0 and 1 (fixed by the
    measured state: the inputs first move the heading at k = 2) and brings the centre back."""
    from controllers import NMPCPolicy
    from corridor_env.runner import run_episode

    env = CorridorTrackingEnv("recovery_line", n_samples=100)
    start = {"initial_lateral_error": 0.08, "initial_heading_error": -0.05}
    res = {v: run_episode(env, NMPCPolicy.from_env(env, variant=v), options=start)
           for v in ("improved", "footprint", "improved_footprint")}
    clear = {v: r.log.wall_clearance for v, r in res.items()}
    assert clear["improved_footprint"][0] < 0                        # the start is through the wall
    assert np.all(clear["improved_footprint"][2:] >= 0)
    assert clear["improved"][2:].min() < clear["improved"][0]        # improved swings it further out
    d_safe = P.d_safe
    assert np.all(np.abs(res["footprint"].log.e_lat) > d_safe)      # footprint: never back inside
    fp = res["improved_footprint"]
    assert np.all(np.abs(fp.log.e_lat[-50:]) <= d_safe)
    assert fp.metrics["viol_pct"] < 0.5 * res["footprint"].metrics["viol_pct"]
    assert all(i["success"] for i in fp.log.policy_info)


def test_improved_footprint_inner_wall_of_the_circle():
    """Recovery circle (start 0.10 m towards the centre: the inner edge touches the inner wall).
    On an inner wall the deepest body point is on the long edge, not a corner: with the edge
    points the body stays within their sampling error (0.15 m to the nearest point:
    0.15² / (2 (R - W_aisle/2)) = 8 mm) plus the smoothing, where ``improved`` goes 70 mm
    through; the centre still recovers into the corridor."""
    from controllers import NMPCPolicy
    from controllers.nlp import BODY_EDGE_POINTS, FOOTPRINT_SMOOTHING
    from corridor_env.runner import run_episode

    env = CorridorTrackingEnv("recovery_circle", n_samples=120)
    spacing = P.robot_length / (BODY_EDGE_POINTS + 1)
    tol = (spacing / 2) ** 2 / (2 * (env.path.radius - P.aisle_width / 2)) + FOOTPRINT_SMOOTHING
    imp = run_episode(env, NMPCPolicy.from_env(env, variant="improved"), seed=0)
    fp = run_episode(env, NMPCPolicy.from_env(env, variant="improved_footprint"), seed=0)
    assert imp.metrics["clearance_min"] < -5 * tol
    assert fp.metrics["clearance_min"] >= -tol
    assert np.all(np.abs(fp.log.e_lat[-60:]) <= P.d_safe)


def test_improved_footprint_nlp_layout():
    """Centre rows and body rows, each with their own slack; the body slack's exact penalty."""
    from controllers.nlp import BODY_EDGE_POINTS, BODY_LAMBDA_LIN, FOOTPRINT_SMOOTHING, NLPProblem
    from controllers.nmpc_settings import settings_from_env
    from corridor_env.costs import EXTRA_VARIANTS, VARIANT_NAMES

    assert "improved_footprint" in EXTRA_VARIANTS and "improved_footprint" in VARIANT_NAMES
    env = CorridorTrackingEnv("recovery_line", n_samples=10)
    s = settings_from_env(env, "improved_footprint", shooting="single")  # the layout without states
    prob = NLPProblem(s)
    N = s.prediction_horizon
    assert prob.n_w == 2 * N + 2 * N and prob.n_g == 4 * N
    assert np.allclose(prob.ubg, [P.d_safe, P.d_safe, P.aisle_width / 2, P.aisle_width / 2] * N)
    assert prob.body_penalty.lambda_lin == BODY_LAMBDA_LIN
    assert prob.body_penalty.rho_base == s.penalty.rho_base and prob.body_penalty.gamma == s.penalty.gamma
    # the body rows against a hand-computed pose: aligned, centre 0.08 m left -> left side 0.58 m
    P0 = np.zeros(prob.n_p)
    P0[:5] = [0.0, 0.08, 0.0, 0.5, 0.0]
    rows = P0[5:].reshape(N + 1, 7)
    rows[:, 0] = 0.025 * np.arange(N + 1)
    rows[:, 3] = 0.5
    w = prob.initial_guess(P0)
    g = prob.constraints(w, P0).full().ravel()
    S_body0 = w[3 * N]
    # nested smooth maximum of the 2 + BODY_EDGE_POINTS left points: max <= row <= max + (n - 1) eps
    assert 0.58 <= g[2] + S_body0 <= 0.58 + (1 + BODY_EDGE_POINTS) * FOOTPRINT_SMOOTHING


def test_ipopt_multipliers_are_made_complementary_before_they_warm_start_qrqp():
    """qrqp (the QP solver of multiple shooting) takes the multipliers it is warm-started with as
    its initial working set. IPOPT's interior multipliers of inactive bounds and rows are cleared
    first (NLPProblem.complementary_multipliers); without that, the body variant's SQP fails on
    the steps after its IPOPT cold start and each needs an IPOPT retry."""
    import gymnasium as gym
    from test_nmpc_compiled import params_vector

    from controllers.nmpc import NMPCPolicy

    env = gym.make("CorridorTracking-v0", scenario="nominal_line", n_samples=8)

    def sources(clear: bool) -> list:
        pol = NMPCPolicy.from_env(env, variant="improved_footprint", compiled=False)
        assert pol.settings.shooting == "multiple" and pol._clear_inactive
        pol._clear_inactive = clear
        obs, _ = env.reset(seed=0)
        out = []
        for _ in range(4):
            a, _ = pol.predict(obs)
            out.append(pol.last_info["fallback_source"])
            obs = env.step(a)[0]
        return out

    assert sources(True)[1:] == [None, None, None]
    assert "ipopt" in sources(False)[1:]
    # the rule itself: a multiplier survives only on an active bound or row (equalities always)
    pol = NMPCPolicy.from_env(env, variant="improved_footprint", compiled=False)
    prob = pol.problem
    env.reset(seed=0)
    P = params_vector(prob, env.unwrapped)
    w = prob.initial_guess(P)
    w[0] = prob.ubw[0]
    w[1] = 0.5 * (prob.lbw[1] + prob.ubw[1])
    lam_w, lam_g = prob.complementary_multipliers(w, P, np.ones(prob.n_w), np.ones(prob.n_g))
    assert lam_w[0] == 1.0 and lam_w[1] == 0.0
    g = prob.constraints(w, P).full().ravel()
    inactive = (g < prob.ubg - 1e-3) & (g > prob.lbg + 1e-3)
    assert inactive.any() and not lam_g[inactive].any()
    assert (lam_g[prob.lbg == prob.ubg] == 1.0).all()  # the model rows
    # a corridor row on its bound keeps its multiplier: raise the slack of step 3 until the
    # centre row e_lat,3 - S_3 <= d_safe is active (its slack is the variable after the inputs)
    N = prob.N
    n_dyn = 5 * N
    row = n_dyn + 3 * (prob.n_g - n_dyn) // N          # first row of step 3
    assert prob.ubg[row] == pytest.approx(env.unwrapped.params.d_safe)
    w2 = w.copy()
    w2[2 * N + 3] += g[row] - prob.ubg[row]            # S_3 moved so that the row is on its bound
    g2 = prob.constraints(w2, P).full().ravel()
    assert g2[row] == pytest.approx(prob.ubg[row], abs=1e-12)
    _, lam_g2 = prob.complementary_multipliers(w2, P, np.ones(prob.n_w), np.ones(prob.n_g))
    assert lam_g2[row] == 1.0


def test_qrqp_settings_for_the_body_variants_degenerate_qps(monkeypatch):
    """qrqp's dual tolerance (controllers.modes.QRQP_DUAL_INF_TOL, 1e-4 against CasADi's 1e-8).
    On the body variant's degenerate QPs (gradient entries of 1e6, the exact penalty) qrqp cannot
    reach |du| <= 1e-8: it alternates enforcing and dropping a row up to its iteration cap, the SQP
    then ends on a zero step and the step needs an IPOPT retry. Two random starts that show it:
    5 retries with 1e-8, 1 with the project's tolerance (both at the project's iteration limit,
    controllers.modes.QRQP_MAX_ITER, whose value is checked here)."""
    import gymnasium as gym

    from controllers import NMPCPolicy, solvers

    opts = solvers.SolverOptions().casadi_options("multiple")
    assert opts["qpsol"] == "qrqp"
    assert opts["qpsol_options"]["dual_inf_tol"] == solvers.QRQP_DUAL_INF_TOL == 1e-4
    assert opts["qpsol_options"]["max_iter"] == solvers.QRQP_MAX_ITER == 30
    assert "dual_inf_tol" not in solvers.SolverOptions().casadi_options("single")["qpsol_options"]

    def retries() -> int:
        n = 0
        for scenario, seed in (("nominal_circle", 2), ("recovery_line", 3)):
            env = gym.make("CorridorTracking-v0", scenario=scenario, n_samples=201,
                           initial_error_range=(0.12, 0.3))
            pol = NMPCPolicy.from_env(env, variant="improved_footprint", compiled=False)
            obs, _ = env.reset(seed=seed)
            done = False
            while not done:
                action, _ = pol.predict(obs)
                n += "ipopt_retry" in pol.last_info["steps"]
                assert pol.last_info["success"]
                obs, _, term, trunc, _ = env.step(action)
                done = term or trunc
            env.close()
        return n

    assert retries() <= 2
    from controllers import modes

    monkeypatch.setattr(modes, "QRQP_DUAL_INF_TOL", 1e-8)  # CasADi's default tolerance
    assert retries() >= 4
