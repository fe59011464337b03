"""railtwin's surrogate: a torch model of Tγ per wheel trained on the physics stack."""


def load_model(path=None, *, vehicle=None):
    """Load a trained surrogate (when ``path`` is None the shipped one of ``vehicle`` under
    ``models/``, default the locomotive's).

    Thin re-export of :func:`surrogate.model.load_model`.
    """
    from surrogate.model import load_model as _load

    return _load(path, vehicle=vehicle)


__all__ = ["load_model"]
