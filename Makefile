# The two commands the README starts with. Both install what they need first.
# ENCORE_LIBERO=1 (or an existing .venv-libero) adds LIBERO's worker environment: `make serve` then starts
# LIBERO workers beside the others, and `make test` runs the LIBERO tests in it.
.PHONY: serve test bench container-test

LIBERO := $(if $(filter 1,$(ENCORE_LIBERO)),.venv-libero/.bootstrapped,$(wildcard .venv-libero/.bootstrapped))
LIBERO_TESTS ?= -m "not slow"

serve: .venv/.bootstrapped $(LIBERO)
	ENCORE_LIBERO_WORKERS=$${ENCORE_LIBERO_WORKERS:-$(if $(wildcard .venv-libero/bin/python),1,0)} .venv/bin/encore serve

test: .venv/.bootstrapped $(LIBERO)
	.venv/bin/python -m pytest
	@if [ -x .venv-libero/bin/python ]; then \
		echo ".venv-libero: the LIBERO tests ($(LIBERO_TESTS))"; \
		.venv-libero/bin/python -m pytest tests/test_libero.py $(LIBERO_TESTS); \
	fi

.venv/.bootstrapped: pyproject.toml scripts/bootstrap
	scripts/bootstrap
	touch $@

.venv-libero/.bootstrapped: pyproject.toml scripts/bootstrap scripts/libero-requirements.txt
	scripts/bootstrap --libero-only

# The image built and tested as a containerized deployment (docker or podman; about 15 minutes here).
container-test:
	scripts/container-test
