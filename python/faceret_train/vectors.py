"""`python -m faceret_train.vectors`: rewrite the cross-language table test vectors
(core/vectors.py; cli.vectors_main)."""

from .cli import vectors_main

if __name__ == "__main__":
    vectors_main()
