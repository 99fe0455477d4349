import pytest

from rtvla.evaluation.success import wilson


def test_wilson_interval_known_values():
    # 149/150 (the default checkpoint's closed-loop result): [0.9632, 0.9988].
    lo, hi = wilson(149, 150)
    assert lo == pytest.approx(0.96321, abs=1e-4) and hi == pytest.approx(0.99882, abs=1e-4)
    lo, hi = wilson(0, 10)
    assert lo == 0.0 and hi == pytest.approx(0.27753, abs=1e-4)
    lo, hi = wilson(5, 10)
    assert lo + hi == pytest.approx(1.0) and lo == pytest.approx(0.23659, abs=1e-4)
    assert wilson(0, 0) == (0.0, 1.0)
