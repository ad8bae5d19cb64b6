"""Router: optimal routes (vs reference searches), v* bounds, wind, regeneration, updates, std."""

from __future__ import annotations

import numpy as np
import pytest
from router_helpers import physics_router, random_network, reference_energy, two_way

from gbe_filters.drivers.sumo_net import bundled_net_path, bundled_routes
from gbe_filters.errors import InputError
from gbe_filters.filters.noise import trip_structure_rel2
from gbe_filters.model.greybox import GreyBoxModel
from gbe_filters.router import Environment, NegativeCycleError, Network, Router
from gbe_filters.router.defaults import physics_model
from gbe_filters.router.search import shortest_path
from gbe_filters.router.speed import optimal_speed, unit_objective


@pytest.mark.parametrize("seed", range(12))
def test_route_energy_equals_reference_bellman_ford_on_random_hilly_graphs(seed):
    rng = np.random.default_rng(seed)
    net = random_network(rng)
    r = physics_router(
        net,
        temperature_c=float(rng.uniform(-10, 35)),
        mass_kg=1100.0,
        wind_speed_ms=float(rng.uniform(0, 15)),
        wind_from=float(rng.uniform(0, 360)),
    )
    assert r.costs.energy_j.min() < 0  # steep downhill edges regenerate
    for _ in range(4):
        s, t = (int(x) for x in rng.integers(0, net.n_edges, 2))
        route = r.route(s, t)
        assert route.energy_j == pytest.approx(
            reference_energy(net, r.costs.energy_j, s, t), rel=1e-9, abs=1e-6
        )
        assert route.index[0] == s and route.index[-1] == t
        # consecutive edges are connected
        for a, b in zip(route.index[:-1], route.index[1:], strict=True):
            assert b in net.succ_indices[net.succ_indptr[a] : net.succ_indptr[a + 1]]


def test_johnson_fallback_when_regimes_have_different_grade_coefficients():
    rng = np.random.default_rng(7)
    net = random_network(rng, n_nodes=8, n_streets=14)
    th = physics_model().theta["main"]
    tail = th.copy()
    tail[8] *= 1.3  # a tail-regime b_03 unlike the main one: the gravity potential is no longer exact
    cov = np.eye(21)
    model = GreyBoxModel({"main": th, "tail": tail}, {"main": cov, "tail": cov})
    r = Router(net, model, Environment.make(15.0, 1000.0, 15.0, "N"))
    assert len(set(np.round(r.costs.kappa, 6))) == 2  # both regimes present
    reduced = r.costs.energy_j[net.succ_indices] + r._potential[net.arc_tail] - r._potential[net.succ_indices]
    assert reduced.min() < 0  # so Bellman-Ford potentials are needed
    for s, t in rng.integers(0, net.n_edges, size=(6, 2)):
        assert r.route(int(s), int(t)).energy_j == pytest.approx(
            reference_energy(net, r.costs.energy_j, int(s), int(t)), rel=1e-9, abs=1e-6
        )


def test_negative_cycle_is_a_specific_error():
    net = two_way([(0, 0), (100, 0), (100, 100)], [(0, 1, 10.0), (1, 2, 10.0), (2, 0, 10.0)])
    with pytest.raises(NegativeCycleError, match="negative total energy"):
        shortest_path(net, -np.ones(net.n_edges), 0, 3)


def test_downhill_regeneration_is_used_not_clipped():
    # two ways from 0 to 3: over a valley (down 100 m, up 100 m, 2 x 1000 m) or flat around (2 x 1200 m)
    xy = [(0, 0), (1000, 0), (2000, 0), (1000, 1100), (-100, 0), (2100, 0)]
    z = [100.0, 0.0, 100.0, 100.0, 100.0, 100.0]
    streets = [(4, 0, 13.89), (0, 1, 13.89), (1, 2, 13.89), (0, 3, 13.89), (3, 2, 13.89), (2, 5, 13.89)]
    net = two_way(
        xy, streets, z, stretch=[1.0, 1.0, 1.0, 1200 / np.hypot(1000, 1100), 1200 / np.hypot(1000, 1100), 1.0]
    )
    r = physics_router(net, temperature_c=20.0, mass_kg=1000.0)
    down = net.index("0-1")
    assert r.costs.energy_j[down] < 0  # 10 % downhill: regeneration beats the road load
    route = r.route("4-0", "2-5")
    assert route.edges == ("4-0", "0-1", "1-2", "2-5")  # the valley: gravity cancels, it is shorter
    assert route.energy_j == pytest.approx(route.edge_energy_j.sum())
    clipped = np.maximum(r.costs.energy_j, 0.0)  # what silently clipping would do
    wrong = shortest_path(net, clipped, net.index("4-0"), net.index("2-5"))
    assert [net.edge_ids[i] for i in wrong] != list(route.edges)


def _wind_square() -> Network:
    # O(0,0) -> Q(1000,1000) either north-then-east or east-then-north; each way has one fast
    # (100 km/h) and one slow (30 km/h) leg, the fast leg facing north on one, east on the other
    xy = [(0, -100), (0, 0), (0, 1000), (1000, 0), (1000, 1000), (1100, 1000)]
    streets = [(0, 1, 13.89), (1, 2, 27.78), (2, 4, 8.33), (1, 3, 27.78), (3, 4, 8.33), (4, 5, 13.89)]
    return two_way(xy, streets)


@pytest.mark.parametrize(("wind_from", "expected_via"), [("N", 3), ("E", 2)])
def test_wind_direction_flips_the_preferred_route(wind_from, expected_via):
    net = _wind_square()
    r = physics_router(net, temperature_c=15.0, mass_kg=1000.0, wind_speed_ms=12.0, wind_from=wind_from)
    route = r.route("0-1", "4-5")
    assert route.edges[1] == f"1-{expected_via}"  # the fast leg runs with a crosswind, not into the wind
    calm = physics_router(net, temperature_c=15.0, mass_kg=1000.0)
    e = [calm.score(["0-1", f"1-{k}", f"{k}-4", "4-5"]).energy_j for k in (2, 3)]
    assert e[0] == pytest.approx(e[1], rel=1e-9)  # without wind the two ways are equivalent


def test_optimal_speeds_inside_bounds_and_match_a_fine_grid():
    net = Network.from_sumo(bundled_net_path())
    r = Router(net, physics_model(), Environment.make(-5.0, 1000.0, 10.0, "N"), speed_fraction=(0.6, 1.0))
    c = r.costs
    assert np.all(c.speed_ms >= 0.6 * net.speed_limit_ms - 1e-12)
    assert np.all(c.speed_ms <= net.speed_limit_ms + 1e-12)
    grid = c.lo_ms[:, None] + (c.hi_ms - c.lo_ms)[:, None] * np.linspace(0, 1, 4001)[None, :]
    f = unit_objective(c.beta[:, None, :], grid, c.wind_ms[:, None])
    got = unit_objective(c.beta, c.speed_ms, c.wind_ms)
    assert np.all(got <= f.min(axis=1) + 1e-9 * np.abs(got))
    interior = (c.speed_ms > c.lo_ms + 1e-6) & (c.speed_ms < c.hi_ms - 1e-6)
    assert interior.any()  # some edges have an interior optimum (not just a bound)
    r2 = Router(net, physics_model(), r.environment, speed_fraction=(0.8, 0.9))
    assert np.all(
        (r2.costs.speed_ms >= 0.8 * net.speed_limit_ms - 1e-12)
        & (r2.costs.speed_ms <= 0.9 * net.speed_limit_ms + 1e-12)
    )


@pytest.mark.parametrize("basis", ["cubic", "signed-square"])
def test_speed_solver_is_exact_for_arbitrary_coefficients(basis):
    rng = np.random.default_rng(3)
    n = 400
    beta = np.stack(
        [
            rng.uniform(-1e5, 1e6, n),
            rng.normal(0, 1e4, n),
            rng.normal(0, 500, n),
            rng.normal(30, 60, n),
            rng.normal(0, 50, n),
        ],
        axis=1,
    )
    w = rng.uniform(-20, 20, n)
    lo = rng.uniform(3, 15, n)
    hi = lo * rng.uniform(1.0, 2.0, n)
    tp = rng.uniform(0, 1e5, n)
    v = optimal_speed(beta, w, lo, hi, tp, basis)
    grid = lo[:, None] + (hi - lo)[:, None] * np.linspace(0, 1, 20001)[None, :]
    a = (beta[:, 0] + tp)[:, None]
    best = unit_objective(beta[:, None, :], grid, w[:, None], a, basis).min(axis=1)
    got = unit_objective(beta, v, w, beta[:, 0] + tp, basis)
    assert np.all((v >= lo) & (v <= hi))
    assert np.all(got <= best + 1e-9 * np.maximum(1.0, np.abs(best)))


def test_update_model_and_environment_reweight_in_place():
    net = Network.from_sumo(bundled_net_path())
    r = physics_router(net, temperature_c=15.0, mass_kg=1000.0)
    e0, v0 = r.costs.energy_j.copy(), r.costs.speed_ms.copy()
    r.update_model(1.1 * r.model.theta["main"])  # every coefficient 10 % up: same v*, energies x 1.1
    assert r.costs.energy_j == pytest.approx(1.1 * e0, rel=1e-9)
    assert r.costs.speed_ms == pytest.approx(v0, rel=1e-9)
    r.update_environment(temperature_c=-5.0)
    assert np.all(r.costs.energy_j > 1.1 * e0)  # heater on: every edge costs more
    with pytest.raises(InputError):
        r.update_model(np.ones(5))
    with pytest.raises(InputError):
        r.update_environment(temperature_c=90.0)


def test_search_weights_are_kept_between_reweights_and_renewed_by_them():
    net = Network.from_sumo(bundled_net_path())
    r = physics_router(net, temperature_c=15.0, mass_kg=1000.0, wind_speed_ms=12.0, wind_from="N")
    od = bundled_routes()["od_pairs"]["diagonal"]
    s, t = net.index(od["from"]), net.index(od["to"])
    w = r.energy_weights()
    assert r.energy_weights() is w  # no re-weight: the same weights
    for change in ({"wind_from": "S"}, {"temperature_c": -10.0}):
        r.update_environment(**change)
        assert r.energy_weights() is not w
        w = r.energy_weights()
        n = net.n_edges
        ref = shortest_path(
            net, r.costs.energy_j, s, t, None, r.costs.seg_energy_j[n:]
        )  # from scratch, no potential
        assert np.array_equal(r.route(s, t).index, ref)
    r.update_model(1.2 * r.model.theta["main"])
    assert r.energy_weights() is not w


def test_local_field_applies_only_within_the_radius():
    net = Network.from_sumo(bundled_net_path())
    r = physics_router(net, temperature_c=-5.0, mass_kg=1000.0)
    origin = bundled_routes()["od_pairs"]["diagonal"]["from"]
    r.update_environment(wind_speed_ms=10.0, wind_from="N", center=origin, radius_m=1000.0)
    c0 = np.asarray(r.network.midpoint_xy[r.network.index(origin)])
    near = np.hypot(*(net.midpoint_xy - c0).T) <= 1000.0
    ns = np.abs(np.cos(np.deg2rad(net.heading_deg))) > 0.9  # north-south edges feel the north wind
    assert np.all(np.abs(r.costs.wind_ms[near & ns]) > 9.0)
    assert np.all(r.costs.wind_ms[~near] == 0.0)
    assert np.all(r.costs.temperature_c == -5.0)
    r.clear_local_field()
    assert np.all(r.costs.wind_ms == 0.0)


def test_energy_std_matches_monte_carlo_over_theta():
    net = Network.from_sumo(bundled_net_path())
    od = bundled_routes()["od_pairs"]["over_hill"]
    m = physics_model(rel_std=0.02)
    r = Router(net, m, Environment.make(10.0, 1100.0, 5.0, "W"))
    route = r.route(od["from"], od["to"])
    rng = np.random.default_rng(0)
    draws = rng.multivariate_normal(m.theta["main"], m.cov["main"], size=400)
    energies = []
    for th in draws:
        r2 = Router(net, m.with_theta("main", th), r.environment)
        energies.append(r2.score(route.edges, route.speeds_ms).energy_j)
    # the draws are over theta only: the parameter part (energy_std_j adds the structure term's prior to it)
    assert np.std(energies) == pytest.approx(route.parameter_std_j, rel=0.12)
    assert route.energy_std_j > route.parameter_std_j > 0


@pytest.mark.parametrize("law", ["constant", "ideal-gas"])
@pytest.mark.parametrize("basis", ["cubic", "signed-square"])
def test_energy_std_equals_the_regressor_form_in_both_regimes(basis, law):
    """Router.energy_std builds phi column by column; the reference sums greybox.regressor per segment (with the
    vehicle's air density law: at -3 C the ideal gas's drag columns are 5.6 % above the reference's)."""
    from gbe_filters.model.greybox import N_DEVICE, is_tail, regressor
    from gbe_filters.model.regen import RegenLimits
    from gbe_filters.model.vehicle import PAPER
    from gbe_filters.router.cost import B03

    net = Network.from_sumo(bundled_net_path())
    rng = np.random.default_rng(3)
    m = physics_model(rel_std=0.03)
    m.tail_basis = basis
    model = GreyBoxModel(
        m.theta,
        {k: np.eye(21) for k in m.cov},
        metadata={},
        tail_basis=basis,
        vehicle=PAPER.with_changes(air_density_law=law),
    )
    mixed = 0
    od = bundled_routes()["od_pairs"]["diagonal"]
    lossy = RegenLimits(efficiency=0.6, max_power_w=20e3, cutoff_speed_ms=2.0)
    for wind, frm, regen in ((1.5, "NE", None), (14.0, "N", lossy), (14.0, "E", lossy), (14.0, "S", None)):
        r = Router(
            net, model, Environment.make(-3.0, 1200.0, wind, frm), regen=regen, allow_extrapolation=True
        )
        route = r.route(od["from"], od["to"])
        c = r.costs
        seg = np.concatenate([route.index, net.n_edges + route.arcs])
        v = np.concatenate([route.speeds_ms, route.internal_speeds_ms])
        w = c.seg_wind_ms[seg]
        phi = regressor(v, c.seg_temperature_c[seg], c.mass_kg, 0.0, w, model.wind_switch_ms, basis, law)
        phi[:, B03] = c.mass_kg * r._segments["grade_sine"][seg]
        phi *= c.scale[seg][:, None]
        phi[:, N_DEVICE:] *= c.link_slope(c.model_energy(v, seg), v, seg)[:, None]
        tail = is_tail(w, model.wind_switch_ms)
        scale = np.sqrt((phi**2).mean(axis=0))
        scale[scale == 0] = 1.0  # every (non-zero) column weighs in the variance
        for k in model.cov:
            model.cov[k][...] = np.cov(rng.normal(size=(21, 60))) / np.outer(scale, scale)
        var = sum(
            float(p @ model.cov[k] @ p)
            for k, sel in (("main", ~tail), ("tail", tail))
            if sel.any()
            for p in [phi[sel].sum(axis=0)]
        )
        mixed += bool(tail.any() and (~tail).any())
        assert r.energy_std(seg, v) == pytest.approx(np.sqrt(var), rel=1e-12)
    assert mixed  # a route with segments in both regimes (tailwind below the -10 m/s switch) was checked


def test_predictive_std_adds_the_learnt_segment_noise_and_the_trip_structure_term():
    """A model with an online model's ``predictive`` terms: the route's std is the std of a *measured* drive."""
    net = Network.from_sumo(bundled_net_path())
    od = bundled_routes()["od_pairs"]["over_hill"]
    m = physics_model(rel_std=0.02)
    env = Environment.make(10.0, 1100.0, 5.0, "W")
    plain = Router(net, m, env).route(od["from"], od["to"])
    # a fitted prior: the parameter part and the structure term's prior (a replay's first trip: sqrt(3) x 5 %)
    s0 = np.sqrt(trip_structure_rel2(0, 0.0, 0.0))
    assert s0 == pytest.approx(np.sqrt(3.0) * 0.05, rel=1e-12) and plain.parameter_std_j > 0
    gross = float(np.abs(np.concatenate([plain.edge_energy_j, [plain.internal_energy_j]])).sum())
    assert plain.energy_std_j**2 == pytest.approx(plain.parameter_std_j**2 + (s0 * gross) ** 2, rel=1e-9)
    learnt = m.with_parameters(
        m.theta, m.cov, {"predictive": {"segment_noise_rel": 0.08, "segment_length_m": 500.0}}
    )
    r = Router(net, learnt, env)
    route = r.score(plain.edges, plain.speeds_ms)
    assert route.parameter_std_j == pytest.approx(plain.parameter_std_j, rel=1e-12)
    seg_e = np.concatenate([route.edge_energy_j, [route.internal_energy_j]])  # what the noise scales with
    assert np.abs(seg_e).sum() >= abs(route.energy_j) - 1e-6
    assert np.abs(seg_e).sum() == pytest.approx(gross, rel=1e-12)
    noise2 = route.energy_std_j**2 - route.parameter_std_j**2 - (s0 * gross) ** 2  # no learnt s: the prior
    # independent 500 m segments: (r G)^2 L / D with G at least the route's net energy
    assert noise2 >= (0.08 * abs(route.energy_j)) ** 2 * 500.0 / route.distance_m * (1 - 1e-9)
    both = Router(
        net,
        m.with_parameters(
            m.theta,
            m.cov,
            {
                "predictive": {
                    "segment_noise_rel": 0.08,
                    "segment_length_m": 500.0,
                    "trip_structure_rel": 0.05,
                }
            },
        ),
        env,
    ).score(plain.edges, plain.speeds_ms)
    assert both.energy_std_j**2 == pytest.approx(
        route.energy_std_j**2 - (s0 * gross) ** 2 + (0.05 * gross) ** 2, rel=1e-9
    )
    for bad in (  # a value that is not a number >= 0: as if not there; a structure term of 0 (files written
        # before it had a prior) is none learnt
        {"segment_noise_rel": "x"},
        {"segment_noise_rel": -1.0},
        {"trip_structure_rel": float("nan")},
        {"trip_structure_rel": 0.0},
    ):
        odd = Router(net, m.with_parameters(m.theta, m.cov, {"predictive": bad}), env)
        assert odd.score(plain.edges, plain.speeds_ms).energy_std_j == pytest.approx(
            plain.energy_std_j, rel=1e-12
        )


def test_the_structure_term_scales_with_the_gross_energy_not_the_net():
    """A drive that climbs and descends to near-zero net energy still carries the error shared along it (payload,
    wind, tyres act on every stretch): the structure part is s x sum |segment energies|, not s x |net|."""
    net = Network.from_sumo(bundled_net_path())
    m = physics_model(rel_std=0.02)
    r = Router(
        net, m.with_parameters(m.theta, m.cov, {"predictive": {"trip_structure_rel": 0.05}}), Environment()
    )
    up_down = np.array([400e3, -390e3])  # 10 kJ net
    assert r.predictive_std(0.0, up_down, 1000.0) == pytest.approx(0.05 * 790e3, rel=1e-12)
    assert r.predictive_std(0.0, np.array([10e3]), 1000.0) == pytest.approx(
        0.05 * 10e3, rel=1e-12
    )  # flat: = net
    assert r.predictive_std(3e3, up_down, 1000.0) == pytest.approx(np.hypot(3e3, 0.05 * 790e3), rel=1e-12)
    # with the segments' lengths, by stretches of the unit distance (500 m here), as a replay learns s on its
    # segments: a climb and a descent inside one stretch are that stretch's net
    assert r.predictive_std(0.0, up_down, 1000.0, np.array([500.0, 500.0])) == pytest.approx(
        0.05 * 790e3, rel=1e-12
    )
    assert r.predictive_std(0.0, up_down, 400.0, np.array([200.0, 200.0])) == pytest.approx(
        0.05 * 10e3, rel=1e-9
    )
    learnt = m.with_parameters(
        m.theta, m.cov, {"predictive": {"trip_structure_rel": 0.05, "segment_length_m": 100.0}}
    )
    finer = Router(net, learnt, Environment())  # stretches of the learnt segment length
    assert finer.predictive_std(0.0, up_down, 400.0, np.array([200.0, 200.0])) == pytest.approx(
        0.05 * 790e3, rel=1e-12
    )


def test_predictive_std_adds_the_segments_correlation_a_replay_learnt():
    """``segment_correlation`` in a model's predictive terms: a route's noise part grows by the factor of a sum of
    correlated segments (correlated_sum_factor of D / L segments); values a hand edit broke count as 0."""
    from gbe_filters.filters.noise import correlated_sum_factor

    net = Network.from_sumo(bundled_net_path())
    od = bundled_routes()["od_pairs"]["over_hill"]
    m = physics_model(rel_std=0.02)
    env = Environment.make(10.0, 1100.0, 5.0, "W")
    plain = Router(net, m, env).route(od["from"], od["to"])
    terms = {"segment_noise_rel": 0.08, "segment_length_m": 500.0, "trip_structure_rel": 0.05}

    def noise2(extra):
        model = m.with_parameters(m.theta, m.cov, {"predictive": {**terms, **extra}})
        route = Router(net, model, env).score(plain.edges, plain.speeds_ms)
        gross = float(np.abs(np.concatenate([route.edge_energy_j, [route.internal_energy_j]])).sum())
        return route.energy_std_j**2 - route.parameter_std_j**2 - (0.05 * gross) ** 2

    white = noise2({})
    rho = [0.5, 0.2, 0.05]
    f = correlated_sum_factor(rho, plain.distance_m / 500.0)
    assert f > 1.5 and noise2({"segment_correlation": rho}) == pytest.approx(white * f, rel=1e-9)
    for bad in (["x", 0.2], [-0.5], [float("nan")], "0.5", [0.1, 0.1, 0.1, 0.1]):
        got = noise2({"segment_correlation": bad})
        want = white * correlated_sum_factor(
            [0.0, 0.2] if bad == ["x", 0.2] else [], plain.distance_m / 500.0
        )
        assert got == pytest.approx(want, rel=1e-9), bad
