"""The flyable ceiling (margin --oracle): the largest Delta at which every sign corner's
recovery window [t_switch, t_switch + 20 s] from the trim before the switch is flyable
(oracle/feasible.py: proved by a replay through the compiled plant), by the margin's bisection.

A Delta fails when a corner is not flyable (IPOPT's infeasibility at the oracle's 10 ms
interval, or a failed solve: counted as not flyable, never hidden in a pass); no corner is
started after that. The bisection reuses what it found: each corner is tried first with the
commands that flew it at the nearest Delta tried and those that flew an identical corner (the
same model: margin.identical_to) at this Delta, replayed; only where none holds is IPOPT asked.
Corners found not flyable at an earlier Delta go first (a failing Delta ends sooner), and at
most `workers` corners are in flight, so each starts with all that is known by then. Each Delta
tried keeps every corner's record (status, how it was shown, seconds).
"""

from __future__ import annotations

from concurrent.futures import FIRST_COMPLETED, Future, wait
from typing import Any, Mapping

import numpy as np

from ..oracle.request import DEFAULT_INTERVAL, RECOVERY
from ..sim.simulate import held_signals
from .pool import POLL_SECONDS


def corner_flyable(job: tuple[dict[str, Any], int, tuple[Any, ...], Any]
                   ) -> tuple[dict[str, Any], np.ndarray | None]:
    """One corner's recovery window: (scenario, corner, witnesses, window) -> (record,
    commands)."""
    from ..core.scenario import model_of
    from ..oracle.feasible import flyable
    from .points import corner_signs

    base, corner, witnesses, window = job
    n = model_of(base).n_params
    s = {**base, "uncertainty": {**base["uncertainty"], "signs": list(corner_signs(corner, n))}}
    record, cmd = flyable(s, witnesses, window)
    return {"corner": corner, **record}, cmd


def oracle_ceiling(base: Mapping[str, Any], tol: float, bracket: tuple[float, float],
                   executor: Any, workers: int, *, quiet: bool = False) -> dict[str, Any]:
    """Bisection of the flyable ceiling over bracket; every Delta tried with its corners."""
    from ..core.scenario import model_of
    from ..oracle.feasible import Witness
    from ..oracle.recovery import recovery_window
    from .margin import bisect, identical_to
    from .points import corner_signs, signs_label

    def say(text: str) -> None:
        if not quiet:
            print(text, flush=True)

    model = model_of(dict(base))
    n = model.n_params
    window = recovery_window(dict(base), (0.0,) * len(model.outputs))  # the same for every Delta
    tried: dict[float, list[dict[str, Any]]] = {}
    flown: dict[float, dict[int, np.ndarray]] = {}  # Delta -> corner -> commands that fly it
    not_flyable: set[int] = set()

    def witnesses(corner: int, delta: float) -> tuple[Witness, ...]:
        out = []
        near = sorted((d for d in flown if corner in flown[d]), key=lambda d: abs(d - delta))
        if near:
            out.append(Witness(f"its commands at Delta = {near[0]:g}", flown[near[0]][corner]))
        here = flown.get(delta, {})
        out += [Witness(f"corner {c['corner']}'s commands (the same model)", here[c["corner"]])
                for c in identical_to(corner, delta, model) if c["corner"] in here]
        return tuple(out)

    def holds(delta: float) -> bool:
        s = {**base, "uncertainty": {**base["uncertainty"], "delta": delta}}
        flown[delta] = {}
        queue = sorted(range(2 ** n), key=lambda c: (c not in not_flyable, c))
        running: dict[Future, int] = {}
        done: list[dict[str, Any]] = []
        failed = False
        while running or (queue and not failed):
            with held_signals():  # a signal never lands inside concurrent.futures' locking
                while queue and not failed and len(running) < workers:
                    c = queue.pop(0)
                    running[executor.submit(corner_flyable,
                                            (s, c, witnesses(c, delta), window))] = c
            finished: set[Future] = set()
            while not finished:  # in polls, a signal taking effect between them (pool.gather)
                with held_signals():
                    finished, _ = wait(running, POLL_SECONDS, return_when=FIRST_COMPLETED)
            for future in finished:
                del running[future]
                record, cmd = future.result()
                c = record["corner"]
                done.append({**record, "label": signs_label(corner_signs(c, n))})
                if cmd is not None:
                    flown[delta][c] = cmd
                else:
                    not_flyable.add(c)
                    failed = True
        tried[delta] = sorted(done, key=lambda r: r["corner"])
        bad = [r for r in tried[delta] if r["status"] != "feasible"]
        say(f"oracle: Delta = {delta:g} {'holds' if not bad else 'fails'} "
            f"({len(done) - len(bad)} of {2 ** n} corners flyable"
            + (f"; not: corner {bad[0]['corner']} ({bad[0]['label']}) {bad[0]['status']})"
               if bad else ")"))
        return not bad

    result = bisect(holds, *bracket, tol, lambda a, b: say(f"oracle: bracket [{a:g}, {b:g}]"))
    say(f"oracle: {result.statement('flyable ceiling')}")
    return {"delta_ceiling": result.lo, "upper_bound": result.hi,
            "statement": result.statement("flyable ceiling"), "brackets": result.brackets,
            "window": f"[t_switch, t_switch + {RECOVERY:g} s] from the trim before the switch",
            "interval": DEFAULT_INTERVAL,
            "criterion": "flyable: commands found that keep the compiled plant inside the "
                         "envelope at every step of the window (replayed at dt); not: IPOPT's "
                         "infeasibility at the interval, or a failed solve",
            "tried": [{"delta": d, "corners": tried[d]} for d in sorted(tried)]}
