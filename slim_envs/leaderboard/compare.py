"""``leaderboard compare A B``: the paired difference on the shared trials and a plain-words verdict."""
from __future__ import annotations

from slim_envs.leaderboard import storage
from slim_envs.leaderboard.stats import Comparison, compare


def verdict(c: Comparison, a_name: str, b_name: str) -> str:
    lo, hi = c.ci
    if c.a_better == 0 and c.b_better == 0:
        return (f"{a_name} and {b_name} score the same on every one of the {c.units} shared trials: "
                "there is no difference to resolve.")
    ahead, behind = (a_name, b_name) if c.diff > 0 else (b_name, a_name)
    size = f"{abs(c.diff):.1f} progress points (95% CI of A - B: {lo:+.1f} to {hi:+.1f}; paired sign-flip p = {c.p:.3g})"
    if c.resolved:
        return f"The grid resolves the difference: {ahead} is ahead of {behind} by {size}."
    why = "the interval includes 0" if lo <= 0.0 <= hi else "p >= 0.05"
    nonzero = c.a_better + c.b_better
    if c.trials_needed:
        more = (f" Resolving a difference this size would take about {c.trials_needed} trials per task "
                f"(80% power), against the {c.grid.trials} shared.")
    elif 2.0 / 2 ** nonzero >= 0.05:
        # Every trial agrees, yet there are too few of them: a sign-flip test cannot go below 2 / 2^n.
        more = (f" With {nonzero} differing trial(s) the sign-flip test cannot reach p < 0.05 (the smallest "
                f"possible p is {2.0 / 2 ** nonzero:.3g}); at least 6 are needed.")
    else:
        more = ""
    return (f"The grid does not resolve the difference: {ahead} is ahead of {behind} by {size}, but {why}; "
            f"on these trials the two are not distinguishable.{more}")


def report(engine, ident_a, ident_b) -> tuple[Comparison, str]:
    a, b = storage.get_entry(engine, ident_a), storage.get_entry(engine, ident_b)
    if a.id == b.id:
        raise ValueError(f"A and B are the same entry ({a.id})")
    c = compare(a.scores, a.grid, b.scores, b.grid)
    a_name, b_name = f"#{a.id} {a.name}", f"#{b.id} {b.name}"
    lines = [
        f"A = {a_name}" + (" [privileged]" if a.uses_privileged else ""),
        f"B = {b_name}" + (" [privileged]" if b.uses_privileged else ""),
        f"shared grid: {c.grid.describe()} = {len(c.grid)} paired episodes, {c.units} paired trials (same seeds)",
        f"progress on the shared grid: A {c.a:.1f}, B {c.b:.1f}; A - B = {c.diff:+.1f} "
        f"[95% paired bootstrap CI {c.ci[0]:+.1f}, {c.ci[1]:+.1f}]",
        f"trials where A is better: {c.a_better}, B is better: {c.b_better}, tied: {c.units - c.a_better - c.b_better}",
        f"paired sign-flip permutation test (two-sided): p = {c.p:.3g}",
        verdict(c, a_name, b_name),
    ]
    return c, "\n".join(lines)
