"""``python -m slung.cli``: the ``slung`` command."""

from ._main import main

if __name__ == "__main__":  # pragma: no cover
    main()
