"""``python -m taxons.cli``: the ``taxons`` command."""

from taxons.cli import main

if __name__ == "__main__":
    main()
