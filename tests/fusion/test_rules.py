"""The fusion rule objects: hand-computed values, today's outputs, the registry, no switches.

Each rule is checked on one cell of ``n = 8`` bins after one reading with the cell in front
(``p(r | R) = 0.05``, ``m(not R) = 0.95``) and one with the cell on the arc
(``min(alpha / r, cap) = A``, the scene of ``test_equations.py``), both in bin 0, the state
built from the rule's own deltas in float32 steps as the kernels add them.
"""

from __future__ import annotations

import doctest
import math
import re
from pathlib import Path

import numpy as np
import pytest

from respgrid import GridSpec, Method, ResponseGrid, SonarModel
from respgrid.errors import ConfigError
from respgrid.fusion import REGISTRY, FusionRule, bayes, get_rule, kernels, registry, rule_for
from respgrid.fusion import dempster_shafer as ds
from respgrid.fusion import winner_take_all as wta

SRC = Path(__file__).resolve().parents[2] / "src" / "respgrid"
N = 8
P0 = 0.08299595679532878  # eq. 9: 1 - 0.5 ** (1 / 8)
A = 0.716197243913529  # alpha / r = 2.864789 m / 4 m


def _layers(rule: FusionRule, a: float, b: float = 0.0) -> dict[str, np.ndarray]:
    """A 1 x 1 grid's stored layers: bin 0 holds (a, b), the others their initial values."""
    out = {}
    for name, initial, value in zip(rule.stored, rule.initial(N), (a, b), strict=False):
        layer = np.full((N, 1, 1), initial, dtype=np.float32)
        layer[0, 0, 0] = value
        out[name] = layer
    return out


def _front_then_arc(rule: FusionRule) -> dict[str, np.ndarray]:
    """The state after a front and an arc reading, added in float32 as the kernels do."""
    front = np.float32(rule.front_delta(SonarModel()))
    arc = np.float32(rule.arc_delta(np.array(A)))
    if len(rule.stored) == 1:  # one layer takes both
        return _layers(rule, np.float32(np.float32(rule.initial(N)[0]) + front) + arc)
    return _layers(rule, arc, front)  # (for a response, against one)


def test_bayes_rule_by_hand() -> None:
    rule = rule_for("bayes")
    assert rule.initial(N) == (float(np.float32(math.log(P0 / (1 - P0)))),)
    assert rule.prior(N) == pytest.approx(P0, rel=1e-15)
    assert rule.front_delta(SonarModel()) == pytest.approx(-2.9444389791664403, rel=1e-15)
    assert float(rule.arc_delta(np.array(A))) == pytest.approx(0.9256761333014588, rel=1e-15)
    layers = _front_then_arc(rule)
    # eq. 27 twice: odds P0 / (1 - P0) times 0.05 / 0.95 times A / (1 - A), p = 0.0118784
    p = rule.responses(layers)
    assert p[0, 0, 0] == pytest.approx(0.011878415356999444, rel=1e-6)
    assert p[1:, 0, 0] == pytest.approx(np.full(N - 1, P0), rel=1e-6)
    # eq. 7: 1 - (1 - p) (1 - P0) ** 7
    assert rule.occupancy(layers)[0, 0] == pytest.approx(0.4612228855666801, rel=1e-6)
    assert rule.occupancy(_layers(rule, rule.initial(N)[0]))[0, 0] == 0.5  # eq. 9: no readings
    assert rule.derived_layers(layers) == {}
    assert rule.conflict(layers) is None


def test_dempster_shafer_rule_by_hand() -> None:
    rule = rule_for("dempster-shafer")
    assert rule.initial(N) == (0.0, 0.0)
    assert rule.prior(N) == 0.0
    assert rule.front_delta(SonarModel()) == pytest.approx(2.995732273553991, rel=1e-15)
    assert float(rule.arc_delta(np.array(A))) == pytest.approx(1.2594758029345303, rel=1e-15)
    layers = _front_then_arc(rule)
    # eq. 29 (Dempster's rule, normalised by 1 - kappa): (A, 0, 1 - A) with (0, 0.95, 0.05)
    kappa = 0.95 * A
    m_r, m_n = A * 0.05 / (1 - kappa), (1 - A) * 0.95 / (1 - kappa)
    assert (m_r, m_n) == pytest.approx((0.11204145314458216, 0.8435606195126468), rel=1e-12)
    assert rule.responses(layers)[0, 0, 0] == pytest.approx(m_r, rel=1e-6)
    assert not rule.responses(layers)[1:].any()
    derived = rule.derived_layers(layers)
    assert set(derived) == {"m_response", "m_no_response"}
    assert derived["m_no_response"][0, 0, 0] == pytest.approx(m_n, rel=1e-6)
    assert rule.occupancy(layers)[0, 0] == pytest.approx(m_r, rel=1e-6)  # eq. 13, one bin
    conflict = rule.conflict(layers)
    assert conflict is not None
    assert conflict[0, 0, 0] == pytest.approx(kappa, rel=1e-6)  # eq. 19


def test_winner_take_all_rule_by_hand() -> None:
    rule = rule_for("winner-take-all")
    assert rule.initial(N) == (0.0, 0.0)
    assert rule.front_delta(SonarModel()) == 0.0  # the kernels compute 1 / s per cell
    assert not rule.arc_delta(np.array([A, 0.5])).any()
    # eq. 31: the arc at 4 m gives Ev(R) = 1/4, the front at 5 m Ev(not R) = 1/5 ...
    layers = _layers(rule, np.float32(1 / 4), np.float32(1 / 5))
    assert rule.responses(layers)[0, 0, 0] == pytest.approx(0.25, rel=1e-7)  # eq. 22
    assert rule.occupancy(layers)[0, 0] == pytest.approx(0.25, rel=1e-7)  # eq. 21
    # ... and a front nearer than the arc (Ev(not R) = 1/3) leaves no belief.
    against = _layers(rule, np.float32(1 / 4), np.float32(1 / 3))
    assert rule.occupancy(against)[0, 0] == 0.0
    assert rule.conflict(layers) is None


@pytest.mark.parametrize(
    ("method", "responses", "occupancy"),
    [
        ("bayes", 0.011878415356999444, 0.4612228855666801),
        ("dempster-shafer", 0.11204145314458216, 0.11204145314458216),
        ("winner-take-all", 0.0, 0.0),  # the front and the arc from one place: a tie, eq. 22
    ],
)
def test_rules_read_a_grid_after_one_arc_and_one_front_reading(
    method: str, responses: float, occupancy: float
) -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 8.2, 2.1, resolution=0.1)
    grid = ResponseGrid(spec, SonarModel(), method=method, directions=N)
    grid.update(0.05, 1.05, 0.0, 4.0)  # cell (10, 40) on the arc
    grid.update(0.05, 1.05, 0.0, 5.0)  # ... and in front
    rule = rule_for(method)
    stored = {name: grid.layers()[name] for name in rule.stored}
    assert rule.responses(stored)[0, 10, 40] == pytest.approx(responses, rel=1e-6)
    assert grid.occupancy()[10, 40] == pytest.approx(occupancy, rel=1e-6)
    np.testing.assert_array_equal(rule.responses(stored), grid.responses())


# Today's outputs (computed with 0.1's code before the rules became objects): a small grid of
# 40 random readings, per method the sums of occupancy and responses, a cell, the maximum and
# the cells above 0.5.
TODAY = {
    "bayes": (290.73712742328644, 381.4434899580359, 0.30307748913764954, 0.9196099042892456, 35),
    "dempster-shafer": (36.26807653903961, 38.07307698842808, 0.0, 0.9975000023841858, 35),
    "winner-take-all": (48.453325390815735, 49.87456142902374, 0.0, 3.0419020652770996, 37),
}


@pytest.mark.parametrize("method", sorted(TODAY))
def test_rules_give_todays_outputs(method: str) -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 3.0, 2.0, resolution=0.1)
    rng = np.random.default_rng(13)
    x, y = rng.uniform(0.3, 2.7, 40), rng.uniform(0.3, 1.7, 40)
    theta, r = rng.uniform(-math.pi, math.pi, 40), rng.uniform(0.3, 2.0, 40)
    r[::5] = math.inf
    grid = ResponseGrid(spec, SonarModel(max_range=2.5), method, N)
    grid.update_many(x, y, theta, r)
    occ, resp = grid.occupancy(), grid.responses()
    got = (float(occ.sum()), float(resp.sum()), float(occ[10, 15]), float(occ.max()))
    assert got == pytest.approx(TODAY[method][:4], rel=1e-12, abs=1e-15)
    assert int((occ > 0.5).sum()) == TODAY[method][4]


def test_merge_adds_evidence_or_takes_the_maximum() -> None:
    parts = (np.array([1.0, 0.0, 2.0]), np.array([0.5, 0.0, 3.0]))
    for method, want in (("bayes", [1.5, 0.0, 5.0]), ("winner-take-all", [1.0, 0.0, 3.0])):
        rule = rule_for(method)
        acc = rule.merge_start((3,))
        for part in parts:
            rule.merge_into(acc, part)
        np.testing.assert_array_equal(rule.merge_end(acc), want)
    wta_rule = rule_for("winner-take-all")  # cells no grid covered: no evidence
    np.testing.assert_array_equal(wta_rule.merge_end(wta_rule.merge_start((2,))), [0.0, 0.0])
    ds_rule = rule_for("dempster-shafer")
    acc = ds_rule.merge_start((3,))
    ds_rule.merge_into(acc, parts[0])
    ds_rule.merge_into(acc, parts[1])
    np.testing.assert_array_equal(ds_rule.merge_end(acc), [1.5, 0.0, 5.0])


def test_values_for_people() -> None:
    occupancy = np.array([[0.0, 0.25, 1.5]])
    b, d, w = (rule_for(m) for m in Method)
    thresholds = [(r.occupied_threshold, r.free_threshold) for r in (b, d, w)]
    assert thresholds == [(0.65, 0.5), (0.65, 0.2), (0.2, 0.05)]
    assert [r.no_evidence for r in (b, d, w)] == [0.5, 0.0, 0.0]
    assert [r.label for r in (b, d, w)] == ["p(O)", "Sup(O)", "Bel(O) / p99.5"]
    np.testing.assert_array_equal(b.display_values(occupancy), [[0.0, 0.25, 1.0]])
    np.testing.assert_array_equal(w.display_values(occupancy), wta.normalised(occupancy))
    np.testing.assert_array_equal(d.image_values(occupancy), occupancy)
    np.testing.assert_array_equal(w.image_values(occupancy), occupancy / 1.5)
    np.testing.assert_array_equal(w.image_values(np.zeros((1, 2))), np.zeros((1, 2)))
    np.testing.assert_array_equal(b.as_probability(occupancy), [[0.0, 0.25, 1.0]])
    np.testing.assert_array_equal(d.as_probability(occupancy), [[0.5, 0.625, 1.0]])
    assert (b.strength_scale(occupancy), w.strength_scale(occupancy)) == (
        1.0,
        wta.evidence_scale(occupancy),
    )
    assert b.summary(occupancy) == "1 cells above 0.5"
    assert d.summary(occupancy) == "1 cells above 0.3"
    assert w.summary(occupancy) == "2 cells with belief > 0 (max 1.5 1/m)"


def test_registry_holds_one_rule_per_method() -> None:
    assert [m.value for m in Method] == ["bayes", "dempster-shafer", "winner-take-all"]
    assert set(REGISTRY) == set(Method)
    assert REGISTRY[Method.BAYES] is bayes.RULE
    assert REGISTRY[Method.DEMPSTER_SHAFER] is ds.RULE
    assert REGISTRY[Method.WINNER_TAKE_ALL] is wta.RULE
    codes = {m: REGISTRY[m].code for m in Method}
    assert codes == {
        Method.BAYES: kernels.BAYES,
        Method.DEMPSTER_SHAFER: kernels.DEMPSTER_SHAFER,
        Method.WINNER_TAKE_ALL: kernels.WINNER_TAKE_ALL,
    }
    for method, rule in REGISTRY.items():
        assert rule.method is method
        assert rule_for(method.value) is rule
        assert rule_for(method) is rule
        assert get_rule(method.value) is rule
        assert rule.values_per_cell(8) == len(rule.stored) * 8 + 1
    assert repr(bayes.RULE) == "BayesRule(method='bayes', code=0)"


def test_registry_refuses_an_unknown_name() -> None:
    with pytest.raises(
        ConfigError,
        match="unknown method 'elfes'; valid methods: 'bayes', 'dempster-shafer', "
        "'winner-take-all'",
    ):
        rule_for("elfes")


# A comparison with a fusion method's name or member: a switch on the method.
_NAME = r"[\"'](bayes|dempster-shafer|winner-take-all)[\"']"
_SWITCH = re.compile(
    r"(==|!=|\bis not\b|\bis\b)\s*Method\.|Method\.\w+\s*(==|!=)"
    rf"|method\s*(==|!=)\s*{_NAME}"
    rf"|(?<!for )method\s+(not\s+)?in\s*[(\[{{][^)\]}}]*{_NAME}"
)


def test_nothing_above_the_rules_switches_on_the_method() -> None:
    """Outside fusion/, code asks the rule object; it never compares methods.

    Filters that pick results by name (``r.variant.method == method``) are not switches;
    neither is the study's ``"classic"`` variant, which is not a fusion method.
    """
    found = []
    for path in sorted(SRC.rglob("*.py")):
        if path.relative_to(SRC).parts[0] == "fusion":
            continue
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
            if _SWITCH.search(line):
                found.append(f"{path.relative_to(SRC)}:{number}: {line.strip()}")
    assert found == []


@pytest.mark.parametrize(
    "line",
    [
        "if grid.method == Method.BAYES:",
        "wta = first.method is Method.WINNER_TAKE_ALL",
        'return 0.5 if method in ("bayes", "classic") else 0.0',
        'if method == "winner-take-all":',
        "if Method.DEMPSTER_SHAFER != grid.method:",
    ],
)
def test_the_switch_pattern_finds_the_old_chains(line: str) -> None:
    assert _SWITCH.search(line)


def test_the_switch_pattern_lets_loops_and_filters_be() -> None:
    for line in (
        'for method in ("dempster-shafer", "winner-take-all"):',
        "return [r for r in results if r.variant.method == method]",
        'if variant.method == "classic":',
    ):
        assert not _SWITCH.search(line)


def test_the_registry_examples_run() -> None:
    result = doctest.testmod(registry)
    assert (result.failed, result.attempted > 0) == (0, True)
