"""The flyable ceiling (margin --oracle): the largest Delta at which the oracle finds, for every
sign corner, a recovery over [t_switch, t_switch + 20 s] from the trim before the switch that
meets every limit (status optimal), by the margin's bisection.

A Delta fails when the oracle finds any corner infeasible or cannot solve it (a failed solve
counts as not flyable: it never hides in a pass); the corners not started then are cancelled.
Each Delta tried keeps the status of every corner solved.
"""

from __future__ import annotations

from typing import Any, Mapping

from ..oracle.request import DEFAULT_INTERVAL, RECOVERY


def corner_status(job: tuple[dict[str, Any], int]) -> dict[str, Any]:
    """One corner's oracle over the recovery window: (scenario, corner) -> its record."""
    from ..core.scenario import model_of
    from ..oracle.recovery import recovery
    from .points import corner_signs

    base, corner = job
    n = model_of(base).n_params
    s = {**base, "uncertainty": {**base["uncertainty"], "signs": list(corner_signs(corner, n))}}
    return {"corner": corner, **recovery(s)}


def oracle_ceiling(base: Mapping[str, Any], tol: float, bracket: tuple[float, float],
                   executor: Any, *, quiet: bool = False) -> dict[str, Any]:
    """Bisection of the flyable ceiling over bracket; every Delta tried with its corners."""
    from ..core.scenario import model_of
    from .margin import bisect
    from .points import corner_signs, signs_label

    def say(text: str) -> None:
        if not quiet:
            print(text, flush=True)

    n = model_of(dict(base)).n_params
    tried: dict[float, list[dict[str, Any]]] = {}

    def holds(delta: float) -> bool:
        s = {**base, "uncertainty": {**base["uncertainty"], "delta": delta}}
        from concurrent.futures import as_completed

        done: list[dict[str, Any]] = []
        futures = [executor.submit(corner_status, (s, c)) for c in range(2 ** n)]
        for future in as_completed(futures):
            if future.cancelled():
                continue
            record = future.result()
            done.append({**record, "label": signs_label(corner_signs(record["corner"], n))})
            if record["status"] != "optimal":  # the Delta fails: the corners not started wait
                for other in futures:
                    other.cancel()
        tried[delta] = sorted(done, key=lambda r: r["corner"])
        bad = [r for r in done if r["status"] != "optimal"]
        say(f"oracle: Delta = {delta:g} {'holds' if not bad else 'fails'} "
            f"({len(bad)} of {len(done)} corners solved not flyable"
            + (f"; first: corner {bad[0]['corner']} ({bad[0]['label']}) {bad[0]['status']})"
               if bad else ")"))
        return not bad

    result = bisect(holds, *bracket, tol, lambda a, b: say(f"oracle: bracket [{a:g}, {b:g}]"))
    say(f"oracle: {result.statement('flyable ceiling')}")
    return {"delta_ceiling": result.lo, "upper_bound": result.hi,
            "statement": result.statement("flyable ceiling"), "brackets": result.brackets,
            "window": f"[t_switch, t_switch + {RECOVERY:g} s] from the trim before the switch",
            "interval": DEFAULT_INTERVAL,
            "tried": [{"delta": d, "corners": tried[d]} for d in sorted(tried)]}
