# pliks_ref: the README's two commands are `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed-stamp
PY     := $(VENV)/bin/python
export VTK_DEFAULT_OPENGL_WINDOW := vtkEGLRenderWindow
export MPLBACKEND := Agg

.PHONY: demo test lab open-model clean-venv

# (Re)create the environment when it is missing or environment.txt / pyproject.toml changed.
$(STAMP): environment.txt pyproject.toml
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r environment.txt
	$(PY) -m pip install -q --disable-pip-version-check --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

demo: $(STAMP)
	$(PY) -m pliks_ref demo

# Unit tests and every notebook (nbmake) in one pytest run.
test: $(STAMP)
	$(PY) -m pytest -q tests --nbmake notebooks --nbmake-timeout=600

lab: $(STAMP)
	$(VENV)/bin/jupyter lab --allow-root --no-browser --notebook-dir=notebooks

# Rebuild data_samples/open_body_model.npz from the anny package (build-only deps, ~0.5 GB + ~2 GB cache).
open-model:
	test -x .venv-build/bin/python || $(PYTHON) -m venv .venv-build
	.venv-build/bin/python -m pip install -q --disable-pip-version-check -r tools/requirements-build.txt
	ANNY_CACHE_DIR=$${ANNY_CACHE_DIR:-$$HOME/.cache/anny} .venv-build/bin/python tools/build_open_body_model.py \
		--out data_samples/open_body_model.npz --card-figures data_samples/model_card_figures.json

clean-venv:
	rm -rf $(VENV)
