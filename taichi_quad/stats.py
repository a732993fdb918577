"""The project's interval statistics, in one place: a 95 % Student t interval over training seeds
(every seeded table) and a 95 % Wilson interval of a pass rate (the per-obstacle figures)."""
import math

# two-sided 95 % Student t quantiles t_{0.975, df}, df = 1..30 (beyond: 1.96)
T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160, 2.145, 2.131,
        2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t_interval(xs):
    """(mean, half-width of the two-sided 95 % t interval, n); half-width None for n < 2."""
    n = len(xs)
    if n == 0:
        return None, None, 0
    m = sum(xs) / n
    if n < 2:
        return m, None, 1
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (n - 1))
    t = T975[n - 2] if n - 1 <= len(T975) else 1.96
    return m, t * sd / math.sqrt(n), n


def wilson(k: int, n: int, z: float = 1.96):
    """The Wilson score interval (lo, hi) of k successes in n trials (95 % at z = 1.96); NaNs for n = 0."""
    if n == 0:
        return (math.nan, math.nan)
    p = k / n
    den = 1 + z * z / n
    mid = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return (float(mid - half), float(mid + half))
