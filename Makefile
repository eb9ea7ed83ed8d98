# pliks_ref: the README's two commands are `make demo` and `make test`; `make notebooks` re-executes the
# notebooks in place with their figures (commit the result).
PYTHON ?= python3
VENV   := .venv
STAMP  := $(VENV)/.installed-stamp
PY     := $(VENV)/bin/python
export VTK_DEFAULT_OPENGL_WINDOW := vtkEGLRenderWindow
export MPLBACKEND := Agg

.PHONY: demo test notebooks notebooks-check train-small lab open-model clean-venv

# (Re)create the environment when it is missing or environment.txt / pyproject.toml changed.
$(STAMP): environment.txt pyproject.toml
	rm -rf $(VENV)
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r environment.txt
	$(PY) -m pip install -q --disable-pip-version-check --no-deps -e .
	$(PY) -m ipykernel install --sys-prefix --name python3 >/dev/null
	touch $(STAMP)

# Writes outputs/demo_*.png and copies them to docs/figures/ (the README shows them).
demo: $(STAMP)
	$(PY) -m pliks_ref demo --figures docs/figures

# Execute every notebook in place with outputs and inline PNG figures (tools/execute_notebooks.py overrides
# MPLBACKEND=Agg for the kernels), record each one's source hash, and write docs/figures/nb_NN.png.
# NOTEBOOKS=notebooks/03_linearised_rotation.ipynb runs only those.
notebooks: $(STAMP)
	$(PY) tools/execute_notebooks.py --timeout 900 $(NOTEBOOKS)

# No execution: are the committed notebooks executed, fresh and within the size budget?
notebooks-check:
	$(PYTHON) tools/execute_notebooks.py --check

# The shipped checkpoint from scratch, ~3 h 2 min on 2 quiet CPU cores (docs/results/training.md): small_base (~2 h 25 min),
# then `small` from its output on other crops (~40 min), then the inference weights (~5 min). Each run resumes
# from its last.pt when interrupted (run `make train-small` again); one whose model.pt exists is skipped.
train-small: $(STAMP)
	test -f runs/small_base/model.pt || $(PY) -m pliks_ref train --config small_base --out runs/small_base
	test -f runs/small/model.pt || $(PY) -m pliks_ref train --config small --out runs/small
	$(PY) tools/ship_checkpoint.py runs/small/model.pt data_samples/pliks_small.pt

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
