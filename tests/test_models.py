"""Generic tests over every model: the builtins, docs/extending.md's tutorial model, and any
`--model-file` (fixtures in conftest.py).

Per model: the compiled C against sympy's independent derivatives of the model's own
equations; the Lie terms against finite differences of a simulated trajectory; strict C99 and
C++17 compiles of every emitted file; byte-identical emission; a wrong relative degree rejected;
the example program's trim and Lie terms. Sample scales come from the definition (trim bounds,
condition values), never from a model's state names.
"""

from __future__ import annotations

import dataclasses
import math
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from ahv_codegen.derive.lie import RelativeDegreeError
from ahv_codegen.derive.model_def import ModelDefinition, output_unit
from ahv_codegen.derive.terms import derive
from ahv_codegen.compiled.model import CompiledModel
from ahv_codegen.sim.trim import TrimPoint, trim
from conftest import (TUTORIAL, TUTORIAL_ID, ModelCase, example_output, run, tutorial_argv,
                      tutorial_line, tutorial_model_source, tutorial_output)
from sympy_reference import reference

RTOL_RMS = 1e-11  # max |C - sympy| over the samples / RMS(sympy), per component
N_SAMPLES = 400
MIN_BRANCH_SHARE = 0.05  # each if_else branch must be selected by this share of the samples


# evaluation of the compiled functions by port name ------------------------------------------
def call(model: CompiledModel, name: str, *rows: np.ndarray) -> dict[str, np.ndarray]:
    """Every output of the emitted function `name` at the rows of its inputs: (N, rows, cols)."""
    fn = model.function(name)
    n = rows[0].shape[0]
    out = fn.map(n).call([ca.DM(np.asarray(r, dtype=float).T) for r in rows])
    shapes = [fn.size_out(k) for k in range(fn.n_out())]
    return {fn.name_out(k): np.asarray(o.full()).reshape(r, n, c).transpose(1, 0, 2)
            for k, (o, (r, c)) in enumerate(zip(out, shapes))}


def lie_terms(model: CompiledModel, X: np.ndarray, P: np.ndarray) -> dict[str, np.ndarray]:
    """channels (N, sum r): every output's chain in order; f (N, n_y); B (N, n_y, n_u)."""
    d = model.definition
    out = call(model, "lie", X, P)
    channels = np.hstack([out[f"y{o.short}"][:, :, 0] for o in d.outputs])
    return {"channels": channels, "f": out["f"][:, :, 0], "B": out["B"]}


# scales read from the definition ------------------------------------------------------------
def _bounds(d: ModelDefinition) -> dict[str, float]:
    bounds = dict(zip(d.trim.unknowns, d.trim.bounds))
    bounds.update({inp: bounds[state] for inp, state in d.trim.tied if state in bounds})
    return bounds


def state_spreads(d: ModelDefinition, point: TrimPoint) -> np.ndarray:
    """Per state: an unknown's trim bound, a tenth of a condition's value, else 0.1."""
    bounds, values = _bounds(d), point.values()
    return np.array([bounds.get(n, 0.1 * abs(values[n]) if n in d.trim.conditions else 0.1)
                     for n in d.state_names])


def input_scales(d: ModelDefinition) -> np.ndarray:
    """Per input: its trim bound (or that of the state it is tied to), else 1."""
    bounds = _bounds(d)
    return np.array([bounds.get(n, 1.0) for n in d.input_names])


@pytest.fixture(scope="session")
def samples(case: ModelCase, operating_trim: TrimPoint) -> tuple[np.ndarray, ...]:
    """Random (X, U, P) around the trim at the operating point; names in trim.positive > 0."""
    d = case.definition
    rng = np.random.default_rng(20250101)
    n = N_SAMPLES
    X = operating_trim.state + state_spreads(d, operating_trim) * rng.uniform(-1, 1,
                                                                               (n, d.n_states))
    U = operating_trim.input + input_scales(d) * rng.uniform(-1, 1, (n, d.n_inputs))
    for names, values in ((d.state_names, X), (d.input_names, U)):
        for j, name in enumerate(names):
            if name in d.trim.positive:
                values[:, j] = np.abs(values[:, j])
    P = rng.uniform(-0.3, 0.3, (n, d.n_params))
    return X, U, P


# (a) sympy cross-check ----------------------------------------------------------------------
def worst_ratio(c: np.ndarray, ref: np.ndarray) -> tuple[float, int]:
    """max |c - ref| / RMS(ref) and the sample where it occurs (inf if RMS is 0, c != ref)."""
    err = np.abs(c - ref)
    worst = int(np.argmax(err))
    rms = float(np.sqrt(np.mean(ref**2)))
    if rms == 0.0:
        return (0.0 if err[worst] <= 1e-300 else np.inf), worst
    return float(err[worst] / rms), worst


@pytest.fixture(scope="session")
def both_sides(case: ModelCase, compiled: CompiledModel, samples) -> tuple[dict, dict]:
    """The same quantities from the compiled C and from sympy, each as (N, k) arrays."""
    X, U, P = samples
    ref_model = reference(case.definition)
    terms = lie_terms(compiled, X, P)
    n = X.shape[0]
    c = {"xdot": call(compiled, "dynamics", X, U, P)["xdot"][:, :, 0],
         "channels": terms["channels"], "f": terms["f"], "B": terms["B"].reshape(n, -1),
         "jac_p": call(compiled, "dynamics_jac_p", X, U, P)["J"].reshape(n, -1)}
    lie = ref_model.lie(X, P)
    ref = {"xdot": ref_model.evaluate("dynamics", X, U, P), "channels": lie["channels"],
           "f": lie["f"], "B": lie["B"].reshape(n, -1),
           "jac_p": ref_model.evaluate("jac_p", X, U, P), "lower": lie["lower"]}
    return c, ref


@pytest.mark.parametrize("group", ["xdot", "channels", "f", "B", "jac_p"])
def test_c_matches_sympy(group: str, case: ModelCase, both_sides, samples) -> None:
    c, ref = both_sides
    X, U, P = samples
    assert c[group].shape == ref[group].shape, (c[group].shape, ref[group].shape)
    failures = []
    for k in range(c[group].shape[1]):
        ratio, i = worst_ratio(c[group][:, k], ref[group][:, k])
        if not ratio <= RTOL_RMS:
            failures.append(
                f"{group}[{k}]: max|C - sympy|/RMS = {ratio:.3e} > {RTOL_RMS:.0e} at sample {i}: "
                f"C = {c[group][i, k]!r}, sympy = {ref[group][i, k]!r}, x = {X[i].tolist()}, "
                f"u = {U[i].tolist()}, p = {P[i].tolist()}")
    assert not failures, f"{case.name}: C disagrees with sympy:\n" + "\n".join(failures)


def test_sympy_confirms_the_relative_degrees(case: ModelCase, both_sides) -> None:
    """sympy's L_G L_f^k y, k < r - 1, vanish at every sample; its B rows do not."""
    _, ref = both_sides
    assert np.all(ref["lower"] == 0.0), f"{case.name}: an input appears below a declared degree"
    d = case.definition
    rows = ref["B"].reshape(-1, len(d.outputs), d.n_inputs)
    assert np.all(np.any(rows != 0.0, axis=2).mean(axis=0) > 0.5), \
        f"{case.name}: an output's input row vanishes: its degree is higher"


def test_every_branch_is_sampled(case: ModelCase, samples) -> None:
    """Each smooth branch (distinct choices of the if_else calls it meets) is cross-checked."""
    X, U, P = samples
    sym = reference(case.definition)
    chosen = sym.branch_index(X, U, P)
    shares: dict[tuple[bool, ...], float] = {}
    for k, b in enumerate(sym.branches):
        path = b.choices[:len(b.conditions)]
        shares[path] = shares.get(path, 0.0) + float(np.mean(chosen == k))
    assert min(shares.values()) >= MIN_BRANCH_SHARE, (
        f"{case.name}: share of the samples per if_else branch {shares}: a branch that few "
        "samples near the operating point select is hardly cross-checked")


# (b) finite differences of a simulated trajectory --------------------------------------------
DT = 1e-3  # RK4 step, s
SPACING = 20  # samples per difference step: H = 0.02 s
HALF_WIDTH = 5  # stencil -5..5: 10th-order accurate
STEPS = 6000
SKIP = 1500  # the first 1.5 s: fast modes excited by the start decay
FD_RTOL = {1: 1e-8, 2: 1e-8, 3: 1e-6, 4: 1e-4}  # per derivative order, of the RMS (10x+ margin)
CHAIN_RTOL = 1e-7  # first differences of the channel states
#: An unstable trim whose fastest mode grows more than e^MAX_GROWTH (a millionfold) over the run
#: is held near the trim (the builtins' grow at most e^11 and fly open loop)
MAX_GROWTH = math.log(1e6)


def fd_weights(order: int, offsets: np.ndarray) -> np.ndarray:
    """Weights w with sum w_j y(t + offsets_j H) = H^order y^(order)(t) + O(H^len)."""
    vander = np.vander(offsets, increasing=True).T
    rhs = np.zeros(len(offsets))
    rhs[order] = math.factorial(order)
    return np.linalg.solve(vander, rhs)


def integrate(model: CompiledModel, x0: np.ndarray, inputs, p: np.ndarray) -> np.ndarray:
    """RK4 of the compiled dynamics from x0 under inputs(t, dx); the deviations x(t_k) - x0 (kept
    as deviations so that a fourth difference does not amplify the rounding of large states)."""
    dynamics = model.function("dynamics")

    def field(dx: np.ndarray, t: float) -> np.ndarray:
        return np.asarray(dynamics(x0 + dx, inputs(t, dx), p)).ravel()

    dx = np.zeros(len(x0))
    out = [dx]
    for k in range(STEPS):
        t = k * DT
        k1 = field(dx, t)
        k2 = field(dx + DT / 2 * k1, t + DT / 2)
        k3 = field(dx + DT / 2 * k2, t + DT / 2)
        k4 = field(dx + DT * k3, t + DT)
        dx = dx + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(dx)
    return np.array(out)


@dataclasses.dataclass(frozen=True)
class Trajectory:
    x0: np.ndarray
    dx: np.ndarray  # (STEPS + 1, n_x) deviations from x0
    u: np.ndarray  # (STEPS + 1, n_u): the inputs applied at each step
    p: np.ndarray


def linearisation(d: ModelDefinition, point: TrimPoint,
                  p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(d x'/d x, d x'/d u) at the trim point: where the open-loop excitation starts."""
    s = derive(d).model
    jac = ca.Function("AB", [s.x, s.u, s.p], [ca.jacobian(s.xdot, s.x), ca.jacobian(s.xdot, s.u)])
    return tuple(np.asarray(M) for M in jac(point.state, point.input, p))


def holding_gain(d: ModelDefinition, point: TrimPoint, p: np.ndarray) -> np.ndarray:
    """An LQR gain K (u = u_trim - K dx) that holds an unstable trim: states and inputs weighted
    by the samples' scales, the states a millionth (nearly the least effort: the unstable poles
    mirrored, slow enough for the RK4 step); an AssertionError when they cannot be reached."""
    from scipy.linalg import solve_continuous_are

    A, Bu = linearisation(d, point, p)
    R = np.diag(1 / input_scales(d) ** 2)
    try:
        P = solve_continuous_are(A, Bu, 1e-6 * np.diag(1 / state_spreads(d, point) ** 2), R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise AssertionError(f"{d.name}: the trim is unstable and its linearisation cannot be "
                             f"held by state feedback ({exc}): the trajectory tests need a "
                             "trim they can stay near") from None
    return np.linalg.solve(R, Bu.T @ P)


def excursion(d: ModelDefinition, point: TrimPoint, dx: np.ndarray) -> tuple[float, str]:
    """The largest |x - x_trim| over the run in units of the samples' spread, and its state."""
    ratio = np.max(np.abs(dx), axis=0) / state_spreads(d, point)
    ratio = np.where(np.isfinite(ratio), ratio, np.inf)
    worst = int(np.argmax(ratio))
    return float(ratio[worst]), d.state_names[worst]


def simulate(compiled: CompiledModel, point: TrimPoint, p: np.ndarray,
             gain: np.ndarray | None = None, scale: float = 1.0) -> Trajectory:
    """From the trim, inputs a percent of their bounds around the trim's, sines of 0.7, 1.3, ..
    rad/s, minus gain dx when a gain holds the state near the trim."""
    d = compiled.definition
    amplitude = 0.01 * scale * input_scales(d)
    omega = 0.7 + 0.6 * np.arange(d.n_inputs)
    feedback = np.zeros((d.n_inputs, d.n_states)) if gain is None else gain

    def inputs(t: float, dx: np.ndarray) -> np.ndarray:
        return (point.input + amplitude * np.sin(omega * t + 0.4 * np.arange(d.n_inputs))
                - feedback @ dx)

    with np.errstate(over="ignore", invalid="ignore"):
        dx = integrate(compiled, point.state, inputs, p)
        u = np.array([inputs(k * DT, dx[k]) for k in range(STEPS + 1)])
    return Trajectory(point.state, dx, u, p)


def trajectory_near_trim(compiled: CompiledModel, point: TrimPoint, p: np.ndarray) -> Trajectory:
    """Open loop when the trim's fastest unstable mode grows at most e^MAX_GROWTH over the run;
    else the same excitation with the state held near the trim by holding_gain (the derivatives
    along any trajectory are what is tested, and a fall makes motion too fast for the
    differences). A failure names what failed: the trim, not the terms."""
    d = compiled.definition
    growth = float(np.max(np.linalg.eigvals(linearisation(d, point, p)[0]).real))
    if growth * STEPS * DT <= MAX_GROWTH:
        tr = simulate(compiled, point, p)
        assert np.all(np.isfinite(tr.dx)), (
            f"{d.name}: the open-loop trajectory from the trim diverged (its fastest mode grows "
            f"at {growth:.3g}/s): the excitation, a percent of trim.bounds, is too strong")
        return tr
    gain = holding_gain(d, point, p)
    held = simulate(compiled, point, p, gain)
    worst, state = excursion(d, point, held.dx)
    scale = 1.0
    for _ in range(4):  # nearly linear near the trim: a smaller excitation, a smaller excursion
        if worst <= 1.0 or not np.isfinite(worst):
            break
        scale *= 0.5 / worst
        held = simulate(compiled, point, p, gain, scale)
        worst, state = excursion(d, point, held.dx)
    assert worst <= 1.0, (
        f"{d.name}: the trim is unstable (growth rate {growth:.3g}/s) and held by state "
        f"feedback {state} still reached {worst:.3g} times its sample spread: the trajectory "
        "tests cannot stay near this trim (a limit of the test's excitation, not an error of "
        "the derivation)")
    return held


@pytest.fixture(scope="session", params=["nominal", "uncertain"])
def trajectory(request, case: ModelCase, compiled: CompiledModel,
               operating_trim: TrimPoint) -> Trajectory:
    """Near the trim (trajectory_near_trim); p zero or a fixed draw within +-0.1."""
    d = case.definition
    p = (np.zeros(d.n_params) if request.param == "nominal"
         else np.random.default_rng(7).uniform(-0.1, 0.1, d.n_params))
    tr = trajectory_near_trim(compiled, operating_trim, p)
    X = tr.x0 + tr.dx
    branches = reference(d).branch_index(X, tr.u, np.broadcast_to(p, (len(X), d.n_params)))
    assert np.all(branches == branches[0]), f"{case.name}: the trajectory changes if_else branch"
    return tr


def _stencil(ks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    offsets = np.arange(-HALF_WIDTH, HALF_WIDTH + 1)
    return ks[:, None] + offsets[None, :] * SPACING, offsets.astype(float)


def _assert_close(fd: np.ndarray, exact: np.ndarray, rtol: float, what: str) -> None:
    err = np.abs(fd - exact)
    rms = np.sqrt(np.mean(exact**2))
    worst = int(np.argmax(err))
    assert err[worst] <= rtol * rms + 1e-12, (
        f"{what}: finite differences of the simulated trajectory and the emitted terms differ "
        f"by {err[worst]:.3g} at sample {worst} (RMS {rms:.3g}, allowed {rtol * rms:.3g})")


def output_derivatives(compiled: CompiledModel, X: np.ndarray, U: np.ndarray,
                       P: np.ndarray) -> np.ndarray:
    """Each output's y^(r) at the rows (N, n_y): the compiled f + B u for a control-affine
    model; sympy's derivative along the whole field for one that is not (its emitted f and B
    are taken at u = 0, and their own check is test_c_matches_sympy)."""
    if derive(compiled.definition).model.affine:
        terms = lie_terms(compiled, X, P)
        return terms["f"] + np.einsum("nij,nj->ni", terms["B"], U)
    return reference(compiled.definition).evaluate("top", X, U, P)


def test_output_derivative_matches_finite_differences(case: ModelCase, compiled: CompiledModel,
                                                       trajectory: Trajectory) -> None:
    """y^(r) from r-th differences of the simulated y equals f + B u: no formula involved."""
    check_output_derivative(compiled, trajectory, case.name)


def check_output_derivative(compiled: CompiledModel, tr: Trajectory, name: str) -> None:
    d = compiled.definition
    ks = np.arange(SKIP, STEPS - HALF_WIDTH * SPACING, 25)
    window, offsets = _stencil(ks)
    X, P = tr.x0 + tr.dx[ks], np.broadcast_to(tr.p, (len(ks), d.n_params))
    exact = output_derivatives(compiled, X, tr.u[ks], P)
    H = SPACING * DT
    for channel, (o, i) in enumerate(zip(d.outputs, d.output_indices)):
        fd = tr.dx[window, i] @ fd_weights(o.degree, offsets) / H**o.degree
        _assert_close(fd, exact[:, channel], FD_RTOL[min(o.degree, 4)],
                      f"{name}: {o.state}^({o.degree})")


def test_channel_chain_matches_finite_differences(case: ModelCase, compiled: CompiledModel,
                                                  trajectory: Trajectory) -> None:
    """Along the trajectory each channel state's derivative is the next channel state, and the
    last one's is f + B u."""
    check_channel_chain(compiled, trajectory, case.name)


def check_channel_chain(compiled: CompiledModel, tr: Trajectory, name: str) -> None:
    d = compiled.definition
    every = np.arange(0, STEPS + 1)
    X, P = tr.x0 + tr.dx, np.broadcast_to(tr.p, (len(every), d.n_params))
    chain = lie_terms(compiled, X, P)["channels"]
    top = output_derivatives(compiled, X, tr.u, P)
    ks = np.arange(SKIP, STEPS - HALF_WIDTH * SPACING, 50)
    window, offsets = _stencil(ks)
    w1 = fd_weights(1, offsets) / (SPACING * DT)
    start = 0
    for channel, o in enumerate(d.outputs):
        for k in range(o.degree):
            fd = chain[window, start + k] @ w1
            exact = chain[ks, start + k + 1] if k < o.degree - 1 else top[ks, channel]
            _assert_close(fd, exact, CHAIN_RTOL,
                          f"{name}: d/dt of {o.state} channel state {k}")
        start += o.degree


# (c) strict compiles ------------------------------------------------------------------------
STRICT = {
    "c99": ["gcc", "-std=c99", "-pedantic", "-Wall", "-Wextra", "-Werror", "-Wno-unused-parameter"],
    "c++17": ["g++", "-x", "c++", "-std=c++17", "-Wall", "-Wextra", "-Werror",
              "-Wno-unused-parameter"],
}


@pytest.mark.parametrize("language", STRICT)
def test_every_emitted_source_compiles_strictly(language: str, case: ModelCase, tmp_path) -> None:
    """C99 with each source's own header forced in first (it must stand alone), and C++17 (the
    closed loop's hexadecimal float literals are C99 and C++17, not C++11)."""
    sources = sorted(case.folder.glob("*.c"))
    assert any(s.name == f"{case.definition.prefix}_model.c" for s in sources), sources
    for source in sources:
        header = source.with_suffix(".h")
        extra = (["-include", str(header)] if header.exists() else []) if language == "c99" \
            else ["-I", str(case.folder)]
        run([*STRICT[language], *extra, "-c", str(source), "-o", str(tmp_path / "a.o")], tmp_path)


def test_every_exported_symbol_is_prefixed(case: ModelCase, tmp_path) -> None:
    prefix = case.definition.prefix
    run([*STRICT["c99"], "-c", str(case.folder / f"{prefix}_model.c"), "-o",
         str(tmp_path / "m.o")], tmp_path)
    listing = run(["nm", "-g", "--defined-only", str(tmp_path / "m.o")], tmp_path).stdout
    names = [line.split()[-1] for line in listing.splitlines() if line.strip()]
    assert f"{prefix}_lie" in names and f"{prefix}_dynamics" in names, names
    assert [n for n in names if not n.startswith(prefix + "_")] == []


# (d) determinism ----------------------------------------------------------------------------
def test_two_emissions_are_byte_identical(case: ModelCase, tmp_path) -> None:
    for out in ("a", "b"):
        run([*case.derive_argv, "--out", str(tmp_path / out)], case.cwd)
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "b").iterdir())
    assert f"{case.definition.prefix}_model.c" in names
    for name in names:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name


# (e) relative degrees verified --------------------------------------------------------------
def test_a_degree_off_by_one_is_rejected(case: ModelCase) -> None:
    d = case.definition
    for k, o in enumerate(d.outputs):
        for degree in (o.degree - 1, o.degree + 1):
            if degree < 1:
                continue
            outputs = tuple(dataclasses.replace(q, degree=degree) if j == k else q
                            for j, q in enumerate(d.outputs))
            with pytest.raises(RelativeDegreeError, match=f"output '{o.state}' has relative"):
                derive(dataclasses.replace(d, outputs=outputs))


# the example program ------------------------------------------------------------------------
def test_example_program_prints_the_trim_and_the_lie_terms(case: ModelCase,
                                                           compiled: CompiledModel) -> None:
    """`make -C FOLDER run` (the tutorial's: as docs/extending.md prints it): a trim of zero
    residual, equal to Python's trim, and the Lie terms of the compiled model at it, each
    number named (with its unit) by the comment line above its line, in the model's order."""
    d = case.definition
    out = run(list(case.example_argv), case.cwd).stdout
    names, printed = example_output(out)
    named = {"trim": [(n, d.unit_of(n)) for n in d.trim.unknowns],
             "x": [(q.name, q.unit) for q in d.states],
             **{f"f_{o.short}": [(f"L_f^{o.degree} {o.state}", output_unit(d, i, o.degree))]
                for i, o in enumerate(d.outputs)}}
    assert set(printed) == set(names) == {*named, "B"}, out
    for key, expected in named.items():
        assert names[key] == expected, (key, out)
    assert [n for n, _ in names["B"]] == [f"b{i + 1}{j + 1}" for i in range(len(d.outputs))
                                          for j in range(d.n_inputs)], out
    assert all(len(names[key]) == len(printed[key]) for key in printed), out
    values = {key: np.array(v, dtype=float) for key, v in printed.items()}
    keys = set(values)
    p0 = np.zeros((1, d.n_params))
    conditions = np.array([d.operating_point])
    residual = call(compiled, "trim_residual", values["trim"][None], conditions, p0)["r"].ravel()
    scale = np.abs(call(compiled, "trim_jacobian", values["trim"][None], conditions, p0)["J"])
    assert np.all(np.abs(residual) <= 1e-12 * (1 + scale.max())), residual
    point = trim(*d.operating_point, model=compiled)
    np.testing.assert_allclose(values["trim"], point.unknowns, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(values["x"], point.state, rtol=1e-15, atol=0)
    terms = lie_terms(compiled, values["x"][None], p0)
    for i, o in enumerate(d.outputs):
        np.testing.assert_allclose(values[f"f_{o.short}"], terms["f"][0, i], rtol=1e-12, atol=0)
    np.testing.assert_allclose(values["B"], terms["B"][0].ravel(), rtol=1e-12, atol=0)
    if case.name == TUTORIAL_ID:  # and it is what docs/extending.md shows
        shown_names, shown = tutorial_output()
        assert shown_names == names and set(shown) == keys, shown
        for k in keys:
            np.testing.assert_allclose(values[k], np.array(shown[k], dtype=float), rtol=1e-12,
                                       atol=0, err_msg=k)


# a mistake in a model file --------------------------------------------------------------------
def test_a_misspelt_name_in_the_equations_stops_derive_in_one_line(tmp_path) -> None:
    """docs/extending.md's model with x.psi_dot misspelt: derive exits 2 with one line naming
    the model and the error, and writes nothing."""
    source = tutorial_model_source()
    assert '"psi": x.psi_dot,' in source
    (tmp_path / "typo.py").write_text(source.replace('"psi": x.psi_dot,', '"psi": x.psi_dt,'))
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.derive", "--model", "typo.py",
                           "--out", "build"], cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1 and "psi_dt" in done.stderr, done.stderr
    assert "equations raised AttributeError" in done.stderr and not (tmp_path / "build").exists()


# the tutorial, as written -------------------------------------------------------------------
#: The mistakes docs/extending.md makes in its model file to show derive's errors: (the text
#: replaced, the doc's replacement).
DOC_MISTAKES = (
    ('Output("theta", 3,', 'Output("theta", 2,'),
    ('Output("theta", 3,', 'Output("theta", 4,'),
    ('"psi": x.psi_dot,', '"psi": x.psi_dot if x.theta > 0 else 0 * x.psi_dot,'),
    ('"psi": x.psi_dot,', '"psi": x.psi_dt,'),
    ('"i": (u.v_tilt - R', '"i": (u.tau_pan - R'),
)


def test_every_error_line_the_doc_quotes_is_what_derive_prints(tmp_path) -> None:
    """Each mistake docs/extending.md shows, made in its model file and derived with its own
    command: exit 2, one line, nothing written; the `error:` lines the doc quotes are exactly
    the lines printed (a message changed in the code and not in the doc fails here)."""
    doc = TUTORIAL.read_text()
    quoted = {line.strip() for line in doc.splitlines() if line.strip().startswith("error: ")}
    source = tutorial_model_source()
    argv = tutorial_argv("python -m ahv_codegen.derive --model")
    model_file = argv[argv.index("--model") + 1]
    printed = set()
    for k, (old, new) in enumerate(DOC_MISTAKES):
        assert old in source and new in doc, (old, new)
        folder = tmp_path / f"mistake{k}"
        folder.mkdir()
        (folder / model_file).write_text(source.replace(old, new))
        done = subprocess.run(argv, cwd=folder, capture_output=True, text=True)
        assert done.returncode == 2 and not (folder / "build").exists(), done.stderr
        assert len(done.stderr.strip().splitlines()) == 1, done.stderr
        printed.add(done.stderr.strip())
    assert quoted == printed, (f"quoted, not printed: {sorted(quoted - printed)}; "
                               f"printed, not quoted: {sorted(printed - quoted)}")


# model files hardened -------------------------------------------------------------------------
def derive_in(folder, model_file: str) -> subprocess.CompletedProcess:
    """`python -m ahv_codegen.derive --model FILE --out build` in folder."""
    return subprocess.run([sys.executable, "-m", "ahv_codegen.derive", "--model", model_file,
                           "--out", "build"], cwd=folder, capture_output=True, text=True)


def assert_refused(done: subprocess.CompletedProcess, folder, *phrases: str) -> None:
    """Exit 2, one line on stderr holding every phrase, nothing written."""
    assert done.returncode == 2, done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert all(p in done.stderr for p in phrases), done.stderr
    assert not (folder / "build").exists()


@pytest.mark.parametrize("branch", [
    '"psi": x.psi_dot if x.theta > 0 else 0 * x.psi_dot,',
    '"psi": x.psi_dot * bool(x.theta),',
    '"psi": (x.theta > 0 and x.psi_dot) or x.psi_dot,',
    '"psi": min(x.psi_dot, 1.0),',
    '"psi": max(x.psi_dot, u.tau_pan),',
])
def test_a_python_branch_on_a_symbol_points_to_if_else(branch: str, tmp_path) -> None:
    """docs/extending.md's model with a Python `if` (bool(), and/or, min/max) on a state or
    input: one line naming the file's line and m.if_else, exit 2, nothing written (CasADi
    alone prints a 40-line traceback)."""
    source = tutorial_model_source()
    (tmp_path / "branchy.py").write_text(source.replace('"psi": x.psi_dot,', branch))
    line = 1 + source.splitlines().index('        "psi": x.psi_dot,')
    assert_refused(derive_in(tmp_path, "branchy.py"), tmp_path, "m.if_else(",
                   f"(branchy.py line {line})")


#: A model file for the decoupling checks: tanks x_k, FEEDS their x', the first as many as there
#: are inputs u_k the outputs; the inputs' values are the trim's conditions.
TANKS = '''
from ahv_codegen.derive.model_def import LoopSpec, ModelDefinition, Output, Quantity, TrimSpec

FEEDS = {feeds}
N, M = len(FEEDS), {inputs}


def equations(m, x, u, p, c):
    return {{f"x{{k + 1}}": eval(rhs, {{}}, {{"x": x, "u": u}}) for k, rhs in enumerate(FEEDS)}}


MODEL = ModelDefinition(
    name="tanks", prefix="tanks", summary="tanks fed through pipes",
    states=tuple(Quantity(f"x{{k + 1}}", "m") for k in range(N)),
    inputs=tuple(Quantity(f"u{{k + 1}}", "m/s") for k in range(M)), params=(Quantity("d", "-"),),
    constants={{}}, equations=equations,
    outputs=tuple(Output(f"x{{k + 1}}", 1, f"level {{k + 1}}", f"l{{k + 1}}") for k in range(M)),
    trim=TrimSpec(conditions=tuple(f"u{{k + 1}}" for k in range(M)),
                  unknowns=tuple(f"x{{k + 1}}" for k in range(N)),
                  residual=tuple(f"x{{k + 1}}" for k in range(N)),
                  guess=(0.0,) * N, bounds=(10.0,) * N),
    operating_point=(0.5,) * M, {loop})
'''
LOOP = 'loop=LoopSpec(noise_states=("x1",), disturbance=(), disturbance_doc="", lagged_input="u1")'


@pytest.mark.parametrize("feeds, inputs, phrases", [
    # a typo in docs/extending.md's model: the tilt motor fed the pan torque, v_tilt read nowhere
    (None, 0, ("input 'v_tilt' enters none of the equations",)),
    (("u.u1 - x.x1", "u.u1 - x.x2", "u.u2 - x.x3"), 2,
     ("input 'u2' enters no output's chain", "B = [L_G L_f^0 x1, L_G L_f^0 x2]")),
    (("u.u1 - x.x1", "u.u1 - x.x2", "u.u2 + u.u3 - x.x3"), 3,
     ("is structurally singular (rank 2 of 3)",)),
    (("u.u1 + u.u2 - x.x1", "u.u1 + u.u2 - x.x2"), 2,
     ("is singular at the trim at u1 = 0.5 m/s, u2 = 0.5 m/s (numerical rank 1 of 2)",)),
], ids=["unused-input", "no-chain", "structural", "at-trim"])
def test_a_singular_decoupling_matrix_is_refused_at_derive(feeds, inputs, phrases,
                                                           tmp_path) -> None:
    """An input no equation reads (any model), or, for a model the loop flies, a B with an
    input in no output's chain, of structural rank below its size, or singular at the trim:
    one line, exit 2, nothing written (before, derive emitted them)."""
    if feeds is None:
        source = tutorial_model_source()
        assert '"i": (u.v_tilt - R' in source
        source = source.replace('"i": (u.v_tilt - R', '"i": (u.tau_pan - R')
    else:
        source = TANKS.format(feeds=repr(feeds), inputs=inputs, loop=LOOP)
    (tmp_path / "model.py").write_text(source)
    assert_refused(derive_in(tmp_path, "model.py"), tmp_path, *phrases)


def test_a_plant_may_have_a_singular_decoupling_matrix() -> None:
    """Parker's plant is emitted though its B is singular (V and h steered by the elevator
    alone): no loop flies it. The same B with a loop would be refused."""
    from ahv_codegen.derive.decoupling import check_decoupling
    from ahv_codegen.derive.model_def import LoopSpec, ModelDefinitionError
    from ahv_codegen.derive.models import load

    plant = load("parker")
    check_decoupling(derive(plant))
    flown = dataclasses.replace(plant, loop=LoopSpec((), (), "", plant.input_names[0]))
    with pytest.raises(ModelDefinitionError, match="enters no output's chain"):
        check_decoupling(derive(flown))


#: An inverted pendulum: a correct model whose trim is unstable (it falls over at sqrt(g/l)).
PENDULUM = '''
from ahv_codegen.derive.model_def import ModelDefinition, Output, Quantity, TrimSpec

G_OVER_L, INERTIA, FRICTION = 100.0, 0.5, 0.05  # 1/s^2 (a 10 cm pendulum), kg m^2, N m s


def equations(m, x, u, p, c):
    return {"theta": x.omega, "omega": G_OVER_L * m.sin(x.theta)
            - FRICTION * (1 + p.d_b) / INERTIA * x.omega + u.tau / INERTIA}


MODEL = ModelDefinition(
    name="pendulum", prefix="pendulum", summary="the inverted pendulum model",
    states=(Quantity("theta", "rad", "angle from upright"), Quantity("omega", "rad/s", "rate")),
    inputs=(Quantity("tau", "N m", "torque"),), params=(Quantity("d_b", "-", "friction error"),),
    constants={}, equations=equations, outputs=(Output("theta", 2, "angle", "a"),),
    trim=TrimSpec(conditions=("theta",), unknowns=("tau",), residual=("omega",), guess=(0.0,),
                  bounds=(12.0,)),
    operating_point=(0.2,))
'''


def test_a_correct_model_with_an_unstable_trim_passes_the_trajectory_tests(tmp_path) -> None:
    """The pendulum falls over within the 6 s open-loop run (before, the trajectory tests failed
    it as if its terms were wrong): held near the trim, its derivatives check out."""
    from ahv_codegen.compiled.model import load_model

    (tmp_path / "pendulum.py").write_text(PENDULUM)
    compiled = load_model(str(tmp_path / "pendulum.py"))
    point = trim(*compiled.definition.operating_point, model=compiled)
    for p in (np.zeros(1), np.array([0.1])):
        with pytest.raises(AssertionError, match="finite differences"):  # fallen: too fast
            check_output_derivative(compiled, simulate(compiled, point, p), "pendulum")
        tr = trajectory_near_trim(compiled, point, p)
        check_output_derivative(compiled, tr, "pendulum")
        check_channel_chain(compiled, tr, "pendulum")


def test_a_trim_that_cannot_be_held_fails_saying_so(tmp_path) -> None:
    """The pendulum beside an unstable mode z the torque cannot reach: the trajectory tests say
    the trim cannot be held (the test's limit), not that a term is wrong."""
    from ahv_codegen.compiled.model import load_model

    source = (PENDULUM.replace('"omega": G_OVER_L', '"z": 5 * x.z + p.d_b, "omega": G_OVER_L')
              .replace('Quantity("omega", "rad/s", "rate")',
                       'Quantity("omega", "rad/s", "rate"), Quantity("z", "-", "unreachable")'))
    (tmp_path / "unreachable.py").write_text(source)
    compiled = load_model(str(tmp_path / "unreachable.py"))
    point = trim(*compiled.definition.operating_point, model=compiled)
    with pytest.raises(AssertionError, match="the trim is unstable and its linearisation cannot "
                                             "be held by state feedback"):
        trajectory_near_trim(compiled, point, np.array([0.1]))


def test_the_example_program_enforces_the_trim_bounds_python_does(tmp_path) -> None:
    """docs/extending.md's model with the current's bound below the hold's 0.38 A: Python's
    trim refuses it and the example program prints the same line and fails (before, it
    printed the trim as valid)."""
    from ahv_codegen.compiled.model import load_model
    from ahv_codegen.sim.trim import TrimError

    source = tutorial_model_source()
    assert "bounds=(5.0, 1.0, 24.0)" in source
    (tmp_path / "tight.py").write_text(source.replace("bounds=(5.0, 1.0, 24.0)",
                                                      "bounds=(0.3, 1.0, 24.0)"))
    with pytest.raises(TrimError) as refused:
        trim(*load_model(str(tmp_path / "tight.py")).definition.operating_point,
             model=load_model(str(tmp_path / "tight.py")))
    assert tutorial_line("no trim at ") == str(refused.value)  # as docs/extending.md shows
    run(derive_in(tmp_path, "tight.py").args, tmp_path)
    done = subprocess.run(["make", "-s", "-C", "build", "run"], cwd=tmp_path,
                          capture_output=True, text=True)
    assert done.returncode != 0 and "trim " not in done.stdout, done.stdout
    assert str(refused.value) in done.stderr.splitlines(), done.stderr


def test_a_model_given_by_path_gets_texts_of_its_own(tmp_path) -> None:
    """docs/extending.md's model: its files say how to regenerate them (derive with its file,
    not `make generate`), name the trim's conditions port c, not the AHV's vh, print compound
    units with one "/" (rad/(s^2 N m), not rad/s^2/N m), and its plant FMU proposes the
    model's own run length, not the paper's 200 s; `derive --check` names the command too."""
    from ahv_codegen.derive.models import load
    from ahv_codegen.fmu.plant_fmu import plant_fmu

    (tmp_path / "gimbal.py").write_text(tutorial_model_source())
    run(derive_in(tmp_path, "gimbal.py").args, tmp_path)
    command = "`python -m ahv_codegen.derive --model gimbal.py --out <this folder>`"
    for path in (tmp_path / "build").iterdir():
        text = path.read_text()
        assert f"Regenerate with {command}." in text and "make generate" not in text, path.name
    header = " ".join((tmp_path / "build" / "gimbal_model.h").read_text().replace(" *", " ")
                      .split())  # the comments' words, their wrapping undone
    assert "in c[2]: pointing psi [rad], theta [rad]" in header and " vh" not in header
    assert "b11 [rad/(s^2 N m)], b12 [rad/(s^2 V)], b21 [rad/(s^3 N m)]" in header
    assert "/N m" not in header
    definition = load(str(tmp_path / "gimbal.py"))
    description = plant_fmu(str(tmp_path / "gimbal.py")).files["modelDescription.xml"].decode()
    from ahv_codegen.core import scenario

    own = scenario.load("paper", {"model": str(tmp_path / "gimbal.py")})["t_final"]
    stop = definition.stop_time if definition.loop is None else own
    assert f'stopTime="{stop!r}"' in description and stop != 200
    (tmp_path / "build" / "gimbal_model.c").write_text("stale")
    done = subprocess.run([sys.executable, "-m", "ahv_codegen.derive", "--model", "gimbal.py",
                           "--out", "build", "--check"], cwd=tmp_path, capture_output=True,
                          text=True)
    assert done.returncode == 1 and done.stderr.strip() == (
        "build is stale: 1 file(s) differ; run "
        "`python -m ahv_codegen.derive --model gimbal.py --out build`"), done.stderr
