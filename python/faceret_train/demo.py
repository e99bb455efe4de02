"""`python -m faceret_train.demo`: the demo pair's generator (characters/demo; cli.demo_main)."""

from .cli import demo_main

if __name__ == "__main__":
    raise SystemExit(demo_main())
