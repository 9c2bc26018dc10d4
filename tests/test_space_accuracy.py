"""The 3-D spatial accuracy study's extrapolation (studies/space_accuracy.py): Richardson through
three meshes of unequal size ratios recovers a known limit and order, and refuses sequences
that do not converge monotonically."""
import pytest

from studies import space_accuracy as sa


@pytest.mark.parametrize("p", [1.0, 2.0, 3.0])
def test_three_levels_of_unequal_ratios_give_the_limit_and_the_order(p):
    h = [1.0, 0.83, 0.67]   # the family's mean element sizes are about this far apart
    q = [5.0 - 0.8 * x ** p for x in h]
    limit, order = sa.extrapolate(h, q)
    assert order == pytest.approx(p, rel=1e-6)
    assert limit == pytest.approx(5.0, rel=1e-9)


@pytest.mark.parametrize("q", [[1.0, 2.0, 1.5], [1.0, 1.1, 1.3], [1.0, 1.0, 1.2]])
def test_oscillating_or_growing_differences_are_not_extrapolated(q):
    limit, order = sa.extrapolate([1.0, 0.8, 0.6], q)
    assert order is None and limit == q[-1]


def test_the_errors_are_judged_against_the_family_and_the_cavity_axis_against_the_same(monkeypatch):
    h = {"hemisphere-x2": 1.0, "hemisphere-x1.7": 0.8, "hemisphere-x1.4": 0.6,
         "hemisphere-x2-hc0.25mm": 0.95, "hemisphere-x2-hc0.125mm": 0.9}
    rows = [dict({n: 10.0 + 4.0 * x ** 2 for n, _, _ in sa.QOIS}, geometry=g, h=x) for g, x in h.items()]
    reference = sa.judged(rows, h_default=0.5)
    for name, (value, order, predicted) in reference.items():
        assert value == pytest.approx(10.0) and order == pytest.approx(2.0)
        assert predicted == pytest.approx(4.0 * 0.25 / 10.0)   # C h^p / q* at the default mesh's h
    finest = next(r for r in rows if r["geometry"] == "hemisphere-x1.4")
    assert finest["err Vd10 3 d"] == pytest.approx(4.0 * 0.36 / 10.0)


def test_the_report_gives_orders_the_cavity_axis_and_the_cheapest_run_per_target():
    h = {"hemisphere-x2": 1.0, "hemisphere-x1.7": 0.8, "hemisphere-x1.4": 0.6,
         "hemisphere-x2-hc0.25mm": 0.95, "hemisphere-x2-hc0.125mm": 0.9}
    rows = [dict({n: 10.0 + 0.5 * x ** 2 for n, _, _ in sa.QOIS}, geometry=g, h=x, tetrahedra=int(1000 / x ** 3),
                 dofs=int(5000 / x ** 3), steps=60, newton=300, wall=100.0 / x ** 3, commit="abc1234")
            for g, x in h.items()]
    text = sa.report(rows, sa.judged(rows, h_default=0.5))
    assert text.count("| 2.00 |") == len(sa.QOIS)          # the order of every quantity
    assert "## The cavity axis" in text and "hemisphere-x2-hc0.125mm" in text
    # 10 + 0.5 h^2 against 10: x2 is 5 % off (the cheapest within 10 %), x1.4 1.8 %
    assert "| Vd10 3 d | hemisphere-x2: 100 s | not reached | not reached |" in text
    assert "| 1.25 |" in text   # the default mesh's predicted error, 0.5 h^2 at h = 0.5, in %
    rows = [dict(r, **{f"err {n}": 0.005 if r["geometry"] == "hemisphere-x1.4" else 0.05 for n, _, _ in sa.QOIS})
            for r in rows]
    text = sa.report(rows, {n: (10.0, 2.0, None) for n, _, _ in sa.QOIS})
    assert "| Vd10 3 d | hemisphere-x2: 100 s | hemisphere-x1.4: 463 s (estimated) | not reached |" in text
    assert "abc1234" in text


def test_a_quantity_that_does_not_converge_gets_no_costs_and_its_distances_are_marked():
    h = {"hemisphere-x2": 1.0, "hemisphere-x1.7": 0.8, "hemisphere-x1.4": 0.6,
         "hemisphere-x2-hc0.25mm": 0.95, "hemisphere-x2-hc0.125mm": 0.9}
    wobble = {"hemisphere-x2": 1.0, "hemisphere-x1.7": -1.0, "hemisphere-x1.4": 2.0}
    rows = [dict({n: 10.0 + 0.5 * x ** 2 for n, _, _ in sa.QOIS}, geometry=g, h=x, tetrahedra=int(1000 / x ** 3),
                 dofs=int(5000 / x ** 3), steps=60, newton=300, wall=100.0 / x ** 3, commit="abc1234")
            for g, x in h.items()]
    for r in rows:
        r["Vd10 1 d"] = 10.0 + wobble.get(r["geometry"], 0.5)
    reference = sa.judged(rows, h_default=0.5)
    assert reference["Vd10 1 d"][1] is None and reference["Vd10 3 d"][1] == pytest.approx(2.0)
    text = sa.report(rows, reference)
    assert "| Vd10 1 d | not determined: no monotone convergence | not determined: no monotone convergence |" in text
    x2 = next(l for l in text.splitlines() if l.startswith("| hemisphere-x2 | 1000 |"))
    assert "*" in x2.split("|")[7] and "*" not in x2.split("|")[8]   # Vd10 1 d marked, Vd10 3 d not
