# ahv-codegen: every target sets up its own virtual environment on first use.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed-stamp

.PHONY: setup generate check-generated run compare figures campaign margin bench cruise fmu docs test test-fast clean

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -e '.[test,docs]'
	touch $(STAMP)

setup: $(STAMP)

## Rebuild the derivatives and the emitted C (and the Python print of the same functions).
generate: $(STAMP)
	$(PY) -m ahv_codegen.derive
	$(PY) -m ahv_codegen.prebuild

## Regenerate in memory and fail if generated/ differs.
check-generated: $(STAMP)
	$(PY) -m ahv_codegen.derive --check

## The main job: the paper scenario, written to results/paper/.
run: $(STAMP)
	$(PY) -m ahv_codegen.sim

## Table 5: the four controllers at Delta = 10 % and 20 %.
compare: $(STAMP)
	$(PY) -m ahv_codegen.sim --compare

## The paper's figures 1-18, three beyond it (19-21) and Table 5 as PNG/PDF with a report (results/report/).
figures: $(STAMP)
	$(PY) -m ahv_codegen.report --out results/report

## The 64 sign corners at Delta = 10 % and 20 % (results/campaign/).
campaign: $(STAMP)
	$(PY) -m ahv_codegen.campaign --corners --delta 0.1 0.2 --out results/campaign

## The robustness margin of rbf-dsc over the 64 corners, with the trim ceiling (results/margin/).
margin: $(STAMP)
	$(PY) -m ahv_codegen.margin --controller rbf-dsc --out results/margin/rbf-dsc

## Speed of the compiled rollout against per-step calls, numpy and the CasADi VM.
bench: $(STAMP)
	$(PY) -m ahv_codegen.bench --json results/bench.json

## Trim and exact Lie terms at the cruise point.
cruise: $(STAMP)
	$(PY) -m ahv_codegen.cruise

## The FMUs (plant: FMI 2.0 Model Exchange and Co-Simulation in one) into dist/.
fmu: $(STAMP)
	$(PY) -m ahv_codegen.fmu --out dist

## The documentation site (site/), built strictly: a broken link, reference or page fails it.
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 $(PY) -m mkdocs build --strict --quiet

## Everything CI runs: generated/ up to date, the documentation built, the whole test suite
## including slow tests.
test: check-generated docs
	$(PY) -m pytest -q -m "slow or not slow"

## The default (fast) suite only.
test-fast: $(STAMP)
	$(PY) -m pytest -q

clean:
	rm -rf $(VENV) build site *.egg-info
