"""simlink.process: the statistics percentiles and SIGTERM as one clean stop."""
import math
import random

from simlink.process import percentiles_us


def nearest_rank(values, q):
    """The nearest-rank percentile: the smallest value with at least q of the values at or below it."""
    v = sorted(values)
    return v[max(1, math.ceil(q * len(v))) - 1]


def test_percentiles_1_to_100_are_the_ranks():
    p = percentiles_us("x", [k * 1000 for k in range(1, 101)])      # 1..100 us, in ns
    assert p == {"x_p50": 50.0, "x_p99": 99.0, "x_max": 100.0}


def test_percentiles_match_the_nearest_rank_definition():
    rng = random.Random(7)
    for n in (1, 2, 3, 7, 10, 99, 100, 101, 1000, 12345):
        values = [rng.randrange(0, 10**7) for _ in range(n)]
        p = percentiles_us("t", iter(values))                         # any iterable (a deque, a generator)
        for key, q in (("p50", 0.5), ("p99", 0.99), ("max", 1.0)):
            assert p[f"t_{key}"] == nearest_rank(values, q) / 1e3, (n, key)


def test_percentiles_of_nothing_are_zero():
    assert percentiles_us("e", []) == {"e_p50": 0.0, "e_p99": 0.0, "e_max": 0.0}
