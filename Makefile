VENV ?= .venv
STAMP := $(VENV)/.hrteam-installed

.PHONY: setup demo test bench clean

$(STAMP): pyproject.toml .ci/setup
	VENV=$(VENV) bash .ci/setup
	touch $@

setup: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/hrteam run

test: $(STAMP)
	$(VENV)/bin/python -m pytest

bench: $(STAMP)
	for b in bench/*.py; do $(VENV)/bin/python $$b || exit 1; done

clean:
	rm -rf $(VENV) runs .pytest_cache
