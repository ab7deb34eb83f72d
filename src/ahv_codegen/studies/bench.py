"""The closed loop's speed, five ways, measured in one process (the command: `ahv bench`).

Workload W: the paper scenario, 200 s at dt = 1 ms (200,000 steps), default structure, rbf-dsc.
  (a) the compiled rollout, one casadi.external call for the whole run;
  (b) a Python loop calling the compiled step through casadi.external once per step;
  (c) the numpy reference loop;
  (d) the CasADi SX virtual machine per step (the same step function, not code-generated);
  (e) as (a), with the conditions of a flight-control test on: sensor noise on every channel,
      a 50 rad/s elevator lag, rate limits and a 10 ms measurement delay.
(b)-(d) run a shorter horizon and are reported per step. The five take turns in each of
--repeats rounds (in reverse order every other round) and the median of each is kept (the least
for the long runs); the ratios come from this one run. Also: whole-process time of the sim CLI on W (warm cache),
generation + compile from a clean cache, independent runs per second on 1 and 2 workers, the
lane-batched rollout (W in every lane, taking its turn with the five ways; per run and step) and
the 64 corners through the campaign API (batched, and with --lanes 1).
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from statistics import median
from typing import Any, Callable

import casadi as ca
import numpy as np

from ..core import scenario as scenarios
from ..derive.loop_layout import noise_channels, run_layout, summary_fields
from ..derive.models import DEFAULT_MODEL
from ..compiled.loop_library import load_loop
from ..compiled.params import RunInputs, run_inputs
from ..core.paths import PROJECT_ROOT
from ..sim.reference_loop import initial_loop_state, run_reference
from ..sim.simulate import start_trim


def _interleaved(ways: dict[str, Callable[[], Any]], rounds: int,
                 pick: Callable[[list[float]], float] = median,
                 times: dict[str, list[float]] | None = None) -> dict[str, float]:
    """pick (the median) of each way's wall times over rounds, the ways taking turns within
    every round, in reverse order every other round, so a slow spell of a shared machine lands
    on all of them alike and the ratios stay meaningful. `times`, if given, receives every
    round's times."""
    times = {} if times is None else times
    times.update({name: [] for name in ways})
    for r in range(rounds):
        for name in (list(ways) if r % 2 == 0 else list(ways)[::-1]):
            start = time.perf_counter()
            ways[name]()
            times[name].append(time.perf_counter() - start)
    return {name: pick(t) for name, t in times.items()}


#: (e): noise on every channel, a 20 ms elevator lag, rate limits and a 10 ms measurement delay;
#: the noise small enough (its cost does not depend on the standard deviations) and the rate
#: limits loose enough that rbf-dsc completes W
CONDITIONS = {"noise": {"seed": 1, "V": 1e-6, "h": 1e-7, "gamma": 1e-9, "alpha": 1e-9, "q": 1e-9},
              "actuators": {"delta_e_bandwidth": 50.0, "delta_e_rate": 5.0, "eta_c_rate": 1.0},
              "delay": {"measurement": 0.01}}


def _workload(overrides: dict | None = None) -> tuple[dict, RunInputs, np.ndarray]:
    s = scenarios.load("paper", overrides)
    point = start_trim(s)
    inputs = run_inputs(s, point.state, point.input)
    xi0 = np.asarray(load_loop(inputs.structure).init(inputs.x0, inputs.u0, inputs.P)).ravel()
    return s, inputs, xi0


def compiled_rollout(inputs: RunInputs, xi0: np.ndarray) -> Callable[[], Any]:
    """(a), (e): the whole of W in one call."""
    loop = load_loop(inputs.structure)
    acc = np.zeros(len(summary_fields(DEFAULT_MODEL)))
    return lambda: loop.rollout(xi0, inputs.P, inputs.run, acc)


def long_run_ways(t_final: float = 4000.0) -> tuple[dict[str, Callable[[], Any]], int]:
    """A long run (the paper scenario for t_final s) three ways: in slices of the default log
    buffer, as every run goes ("sliced"); in the same slices into a loop compiled with a buffer
    for all of its rows ("sliced_same_library"); in one call into that loop ("one"). The last two
    run the same machine code, so their ratio is what slicing costs; the first two differ only
    in the library (the log buffer's size is a constant of the compiled code, and so its layout).
    Also the number of slices."""
    from dataclasses import replace

    from ..sim.simulate import chunk_bounds, rollout

    s = scenarios.load("paper", {"t_final": t_final})
    point = start_trim(s)
    inputs = run_inputs(s, point.state, point.input)
    whole = replace(inputs.structure, log_rows=inputs.n_steps // inputs.log_every + 1)
    sliced, one = load_loop(inputs.structure), load_loop(whole)
    slices = chunk_bounds(inputs, None)
    return {"sliced": lambda: rollout(sliced, inputs, s, point, slices, None),
            "sliced_same_library": lambda: rollout(one, inputs, s, point, slices, None),
            "one": lambda: rollout(one, inputs, s, point, [(0, inputs.n_steps)], None)}, len(slices)


def slice_call_seconds(calls: int = 2000) -> float:
    """What a slice costs beyond its steps: one call of the rollout through the run's buffers
    (arguments set, the compiled call, state and accumulators carried on) advancing no step."""
    from ..sim.simulate import RolloutBuffers

    _, inputs, xi0 = _workload()
    io = RolloutBuffers(load_loop(inputs.structure), inputs, xi0)
    for name in ("k_start", "k_end", "log_end"):  # no step, no row
        io.run[run_layout(DEFAULT_MODEL).slice(name)] = 0.0
    start = time.perf_counter()
    for _ in range(calls):
        io.call()
    return (time.perf_counter() - start) / calls


def steps_done(inputs: RunInputs, xi0: np.ndarray) -> int:
    """Steps the rollout of inputs completes (all of them unless it diverges)."""
    summary = np.asarray(compiled_rollout(inputs, xi0)()[2]).ravel()
    return int(summary[summary_fields(DEFAULT_MODEL).index("steps_done")])


def _python_loop(step: ca.Function, inputs: RunInputs, xi0: np.ndarray, steps: int) -> None:
    dt = inputs.P[0]
    xi = ca.DM(xi0)
    P = ca.DM(inputs.P)
    quiet = ca.DM.zeros(len(noise_channels(DEFAULT_MODEL)))
    for k in range(steps):
        xi, _ = step(xi, P, k * dt, 1.0 if k >= inputs.k_switch else 0.0, quiet)


def per_call(inputs: RunInputs, xi0: np.ndarray, steps: int, step: ca.Function) -> Callable[[], Any]:
    """(b) with the compiled step, (d) with the SX step: a Python loop, one call per step."""
    return lambda: _python_loop(step, inputs, xi0, steps)


def symbolic_step() -> ca.Function:
    """The closed-loop step as an SX Function (the VM evaluates it; nothing is compiled)."""
    from ..derive.closed_loop import ClosedLoop
    from ..derive.loop_layout import DEFAULT_STRUCTURE
    from ..derive.terms import derive

    return ClosedLoop(derive(DEFAULT_MODEL), DEFAULT_STRUCTURE).step_function()


def numpy_loop(inputs: RunInputs, steps: int) -> Callable[[], Any]:
    """(c): the numpy reference loop."""
    xi0 = initial_loop_state(inputs.x0, inputs.u0, inputs.P, inputs.structure)
    return lambda: run_reference(xi0, inputs.P, inputs.structure, steps, inputs.k_switch,
                                 record_every=steps)


def _one_run(_: int) -> float:
    from ..sim.simulate import simulate
    return simulate(scenarios.load("paper")).metrics["rms_h"]


def runs_per_second(workers: int, runs: int) -> float:
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(_one_run, range(workers)))  # warm: each worker loads the library once
        start = time.perf_counter()
        list(pool.map(_one_run, range(runs)))
        return runs / (time.perf_counter() - start)


def batched_rollout(lanes: int) -> tuple[Callable[[], Any], int]:
    """W in `lanes` lanes of one batched call (the sign corners 0, 1, ... at Delta = 0.2, so the
    lanes differ), no log, as a campaign runs it; the callable and the run-steps of one call."""
    from ..compiled.batch_library import load_batch
    from ..sim.batch import prepare_runs
    from .points import corner_signs

    runs = prepare_runs([scenarios.load("paper", {"uncertainty": {
        "delta": 0.2, "signs": list(corner_signs(i, DEFAULT_MODEL.n_params))}}) for i in range(lanes)])
    loop = load_batch(runs[0].inputs.structure, lanes)
    X, P = np.stack([r.xi for r in runs]), np.stack([r.inputs.P for r in runs])
    R, A = np.stack([r.inputs.run for r in runs]), np.zeros((lanes, len(summary_fields(DEFAULT_MODEL))))
    X_out, A_out = np.empty_like(X), np.empty_like(A)
    buffer, call = loop.rollout.buffer()
    for i, array in enumerate((X, P, R, A)):
        buffer.set_arg(i, memoryview(array))
    buffer.set_res(1, memoryview(X_out))
    buffer.set_res(2, memoryview(A_out))

    arrays = (X, P, R, A, X_out, A_out)  # the buffer points into them: keep them alive

    def once() -> None:
        assert arrays
        call()
        if buffer.ret() or A_out[:, summary_fields(DEFAULT_MODEL).index("status")].any():
            raise RuntimeError("the batched rollout of W failed")

    return once, lanes * runs[0].inputs.n_steps


def campaign_runs_per_second(lanes: int | None = None, delta: float = 0.2) -> float:
    """The 64 sign corners at delta through the campaign API (run_campaign, a process pool of
    every core, plots off), into a fresh folder: runs per second of the whole call."""
    from .campaign import run_campaign
    from .spec import CampaignSpec

    spec = CampaignSpec.create(corners=True, delta=delta)
    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        run_campaign(spec, Path(out) / "campaign", plots=False, lanes=lanes)
        return len(spec) / (time.perf_counter() - start)


def cli_seconds() -> float:
    """Whole-process wall time of `python -m ahv_codegen.sim` on W (warm cache)."""
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "ahv_codegen.sim", "--quiet", "--out", out]
        subprocess.run(cmd, check=True, capture_output=True)  # warm the caches
        return _interleaved({"cli": lambda: subprocess.run(cmd, check=True, capture_output=True)},
                            3)["cli"]


def generate_from_clean_seconds() -> float:
    """`make generate` from clean: emit every file, then compile into an empty cache."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "AHV_CODEGEN_CACHE": str(Path(tmp) / "cache")}
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "ahv_codegen.derive", "--out", str(Path(tmp) / "g")],
                       check=True, capture_output=True, cwd=PROJECT_ROOT, env=env)
        subprocess.run([sys.executable, "-m", "ahv_codegen.prebuild"], check=True,
                       capture_output=True, cwd=PROJECT_ROOT, env=env)
        return time.perf_counter() - start


def operation_counts(step: ca.Function) -> tuple[int, int]:
    ops = Counter(step.instruction_id(k) for k in range(step.n_instructions()))
    return step.n_instructions(), ops[ca.OP_EXP]


def measure(repeats: int, short_steps: int, numpy_steps: int, parallel_runs: int,
            long_seconds: float = 4000.0) -> dict:
    _, inputs, xi0 = _workload()
    _, inputs_e, xi0_e = _workload(CONDITIONS)
    vm_step = symbolic_step()
    from ..sim.batch import DEFAULT_LANES

    batched, batched_steps = batched_rollout(DEFAULT_LANES)
    ways = {"a": compiled_rollout(inputs, xi0), "e": compiled_rollout(inputs_e, xi0_e),
            "batched": batched,
            "b": per_call(inputs, xi0, short_steps, load_loop(inputs.structure).step),
            "c": numpy_loop(inputs, numpy_steps),
            "d": per_call(inputs, xi0, numpy_steps, vm_step)}
    for fn in ways.values():  # warm: first calls, caches, allocator
        fn()
    rounds: dict[str, list[float]] = {}
    seconds = _interleaved(ways, repeats, times=rounds)
    a, b = seconds["a"] / inputs.n_steps, seconds["b"] / short_steps
    # (f) / (a) in each round: the spread the machine's other work leaves on the ratio
    per_round = [(ta / inputs.n_steps) / (tf / batched_steps)
                 for ta, tf in zip(rounds["a"], rounds["batched"])]
    c, d = seconds["c"] / numpy_steps, seconds["d"] / numpy_steps
    e = seconds["e"] / steps_done(inputs_e, xi0_e)
    batched_step = seconds["batched"] / batched_steps  # per run and step
    n_ops, n_exp = operation_counts(vm_step)
    long_ways, n_slices = long_run_ways(long_seconds)
    for fn in long_ways.values():
        fn()
    # the least of each: these seconds-long runs are where other work on the machine lands, and
    # it only ever adds time
    long_run = _interleaved(long_ways, repeats, pick=min)
    return {
        "workload": "paper scenario, 200 s at dt = 1 ms, default structure, rbf-dsc",
        "steps": inputs.n_steps,
        "compiled_us_per_step": a * 1e6, "percall_us_per_step": b * 1e6,
        "numpy_us_per_step": c * 1e6, "vm_us_per_step": d * 1e6,
        "percall_over_compiled": b / a, "numpy_over_compiled": c / a, "vm_over_compiled": d / a,
        "conditions_us_per_step": e * 1e6, "conditions_over_compiled": e / a,
        "long_run_t_final": long_seconds, "long_run_sliced_seconds": long_run["sliced"],
        "long_run_one_call_seconds": long_run["one"],
        "long_run_sliced_same_library_seconds": long_run["sliced_same_library"],
        "sliced_over_one_call": long_run["sliced_same_library"] / long_run["one"],
        "sliced_default_library_over_one_call": long_run["sliced"] / long_run["one"],
        "long_run_slices": n_slices, "slice_call_us": slice_call_seconds() * 1e6,
        "n_instructions": n_ops, "n_exp": n_exp, "compiled_ns_per_op": a * 1e9 / n_ops,
        "compiled_run_seconds": a * inputs.n_steps,
        "sim_cli_seconds": cli_seconds(),
        "generate_from_clean_seconds": generate_from_clean_seconds(),
        "runs_per_second_1_worker": runs_per_second(1, parallel_runs),
        "runs_per_second_2_workers": runs_per_second(2, parallel_runs),
        "campaign_runs_per_second": campaign_runs_per_second(),
        "campaign_scalar_runs_per_second": campaign_runs_per_second(lanes=1),
        "lanes": DEFAULT_LANES, "batched_run_step_ns": batched_step * 1e9,
        "batched_over_scalar": a / batched_step,
        "batched_over_scalar_least": min(per_round), "batched_over_scalar_most": max(per_round),
        "cpu_count": os.cpu_count(),
    }


def table(r: dict) -> str:
    rows = [("(a) compiled rollout, one call", r["compiled_us_per_step"], 1.0),
            ("(b) compiled step, one call per step", r["percall_us_per_step"], r["percall_over_compiled"]),
            ("(c) numpy reference", r["numpy_us_per_step"], r["numpy_over_compiled"]),
            ("(d) CasADi SX virtual machine", r["vm_us_per_step"], r["vm_over_compiled"]),
            ("(e) as (a), noise, lag, rates, delays on", r["conditions_us_per_step"],
             r["conditions_over_compiled"])]
    lines = [f"{'':40}{'us/step':>10}{'x (a)':>10}"]
    lines += [f"{name:40}{us:10.3f}{ratio:10.2f}" for name, us, ratio in rows]
    lines += [f"step function: {r['n_instructions']} operations ({r['n_exp']} exp), "
              f"{r['compiled_ns_per_op']:.2f} ns per operation in (a)",
              f"W in (a): {r['compiled_run_seconds']:.3f} s; sim CLI on W, whole process: "
              f"{r['sim_cli_seconds']:.2f} s; generate + compile from clean: "
              f"{r['generate_from_clean_seconds']:.2f} s",
              f"a {r['long_run_t_final']:g} s run in one call: {r['long_run_one_call_seconds']:.2f} s, "
              f"in slices of that library: {r['long_run_sliced_same_library_seconds']:.2f} s "
              f"({r['sliced_over_one_call']:.2f} x), in slices of the default library: "
              f"{r['long_run_sliced_seconds']:.2f} s "
              f"({r['sliced_default_library_over_one_call']:.2f} x); {r['long_run_slices']} slices, "
              f"each call {r['slice_call_us']:.1f} us beyond its steps",
              f"independent runs of W: {r['runs_per_second_1_worker']:.2f} /s on 1 worker, "
              f"{r['runs_per_second_2_workers']:.2f} /s on 2 workers ({r['cpu_count']} cores)",
              f"batched rollout, {r['lanes']} lanes: {r['batched_run_step_ns']:.0f} ns per run and "
              f"step, {r['batched_over_scalar']:.2f} x the runs per second of (a) on one core "
              f"({r['batched_over_scalar_least']:.2f}-{r['batched_over_scalar_most']:.2f} x in "
              "single rounds)",
              f"campaign API, 64 corners at Delta = 0.2, all workers, plots off: "
              f"{r['campaign_runs_per_second']:.2f} runs/s batched, "
              f"{r['campaign_scalar_runs_per_second']:.2f} runs/s with --lanes 1"]
    return "\n".join(lines)
