VENV ?= .venv
STAMP := $(VENV)/.hrteam-installed

.PHONY: setup demo lint test bench clean

$(STAMP): pyproject.toml .ci/setup
	VENV=$(VENV) bash .ci/setup
	touch $@

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/hrteam run

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/mypy

test: $(STAMP)
	$(VENV)/bin/python -m pytest

bench: $(STAMP)
	for b in bench/*.py; do $(VENV)/bin/python $$b || exit 1; done

clean:
	rm -rf $(VENV) runs .pytest_cache
