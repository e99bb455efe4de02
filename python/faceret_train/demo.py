"""`python -m faceret_train.demo`: the demo pair's generator (characters/demo)."""

from .characters.demo.geometry import main

if __name__ == "__main__":
    raise SystemExit(main())
