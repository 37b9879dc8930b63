# The two commands the README starts with. Both install what they need first.
.PHONY: serve test bench

serve: .venv/.bootstrapped
	.venv/bin/encore serve

test: .venv/.bootstrapped
	.venv/bin/python -m pytest

.venv/.bootstrapped: pyproject.toml scripts/bootstrap
	scripts/bootstrap
	touch $@
