"""kinetext: English sentences to 3D human animations (Ghosh et al., ICCV 2021, and beyond).

    import kinetext
    motion = kinetext.load().generate("a person walks forward", seconds=4, seed=0)
    motion.save("walk.bvh")

The Python API lives in `kinetext.api` (the top layer, beside the commands); its names are handed out here on
first use (module `__getattr__`), so `import kinetext` alone loads no model code and the modules below keep their
layer (tests/test_layers.py).
"""

__version__ = "0.1.0"

_API = ("load", "save_takes", "Model", "GeneratedMotion")
__all__ = ["__version__", *_API]


def __getattr__(name: str):
    if name in _API:
        from kinetext import api  # the one upward import, on first use only (tests/test_layers.py FACADE)

        return getattr(api, name)
    raise AttributeError(f"module 'kinetext' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_API})
