"""`python -m faceret_train.vectors`: rewrite the cross-language table test vectors
(core/vectors.py)."""

from .core.vectors import main

if __name__ == "__main__":
    main()
