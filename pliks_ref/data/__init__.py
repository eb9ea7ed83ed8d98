"""Old home of the training set, now :mod:`pliks_ref.learn.data`; ``python -m pliks_ref.data`` still runs its CLI.

``from pliks_ref.data import generate`` (code written from notebook 06) still works, with one
:class:`DeprecationWarning`; new code imports :mod:`pliks_ref.learn.data`. The names are looked up
lazily, so the command line (:mod:`pliks_ref.data.__main__`) runs without the warning.
"""


def __getattr__(name: str):
    import importlib
    import warnings

    if name.startswith("__") and name != "__all__":
        raise AttributeError(name)
    new = importlib.import_module("pliks_ref.learn.data")
    value = getattr(new, name)  # AttributeError for a name it does not have either
    warnings.warn("pliks_ref.data moved to pliks_ref.learn.data (issue 14); import it from there",
                  DeprecationWarning, stacklevel=2)
    globals().update({k: getattr(new, k) for k in new.__all__}, __all__=new.__all__)  # warn once
    return value
