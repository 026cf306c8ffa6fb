# Set-up commands of the contract (../shared/docs/contract.md): venv, test, demo.
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: venv test demo figures clean browser

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	touch $(STAMP)

# The live view's browser test needs Debian's chromium (CI is a fresh machine, as root).
browser:
	@command -v chromium >/dev/null 2>&1 || { \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -q && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium; \
	  else echo "chromium missing: sudo apt-get install -y chromium (the view's browser test needs it)" >&2; fi; }

# Bytecode caching on for the run, whatever the environment says (PYTHONDONTWRITEBYTECODE): the
# project's modules are compiled once, not again in each of the service processes the tests start
# (about 0.1 s of CPU each), and a second run reuses pytest's rewritten test modules (collection
# 13.4 s of CPU, 6.9 s cached).
test: venv browser
	env -u PYTHONDONTWRITEBYTECODE $(PY) -m pytest -q

demo: venv
	mkdir -p out
	$(VENV)/bin/follow sim --plot out/demo.png --summary out/demo.json
	@echo "summary: out/demo.json"
	@echo "plot:    out/demo.png"

# Every README table from the current code (README.md says which commit made each; about an
# hour for all the sim tables on two cores: `python -m follow.figures --list`, `--only NAME`).
figures: venv
	$(PY) -m follow.figures $(FIGURES_ARGS)

clean:
	rm -rf $(VENV) out .pytest_cache
