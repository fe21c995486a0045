# The README's two commands: `make run` and `make test`. Both create the virtualenv
# on first use and reinstall when pyproject.toml changes.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: run test test-under-load bench bench-control bench-faults bench-identify bench-i18n bench-lab lint clean

# One line of progress instead of pip's and setuptools' screens; the whole output is in
# .venv/install.log, and its end is shown if the install fails.
$(STAMP): pyproject.toml
	@echo "setting up $(VENV) (first run, or pyproject.toml changed; ~40 s; log: $(VENV)/install.log)"
	@$(PYTHON) -m venv $(VENV)
	@$(BIN)/python -m pip install --quiet --upgrade pip > $(VENV)/install.log 2>&1 \
		|| { tail -n 40 $(VENV)/install.log; exit 1; }
	@$(BIN)/python -m pip install --quiet -e '.[test]' >> $(VENV)/install.log 2>&1 \
		|| { tail -n 40 $(VENV)/install.log; exit 1; }
	@touch $(STAMP)

# The catalogs: .po (in the repository) -> .mo, at install and whenever a .po changes.
MO := $(patsubst %.po,%.mo,$(wildcard app/i18n/locale/*/LC_MESSAGES/fertibench.po))
$(MO): %.mo: %.po $(STAMP)
	@$(BIN)/python -m app.i18n.catalog compile > /dev/null

run: $(STAMP) $(MO)
	$(BIN)/fertibench $(ARGS)

test: $(STAMP) $(MO)
	$(BIN)/ruff check app devices control tests bench sample_logs
	$(BIN)/python -m mypy
	$(BIN)/python -m pytest

# `make test` twice with both CPUs busy (bench/under_load.py): timing tests must hold.
test-under-load: $(STAMP)
	$(BIN)/python bench/under_load.py

bench: $(STAMP)
	$(BIN)/python bench/tuning.py
	$(BIN)/python bench/loop.py

bench-control: $(STAMP)
	$(BIN)/python bench/control.py

bench-identify: $(STAMP)
	$(BIN)/python bench/identify.py

bench-i18n: $(STAMP) $(MO)
	$(BIN)/python bench/i18n.py

bench-lab: $(STAMP)
	$(BIN)/python bench/lab.py

bench-faults: $(STAMP)
	$(BIN)/python bench/faults.py

clean:
	rm -rf $(VENV) build *.egg-info
