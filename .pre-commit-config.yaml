# `make lint`'s checks before each commit: `.venv/bin/pre-commit install` once (after make setup-dev).
# Local hooks run the venv's pinned ruff and mypy (constraints.txt); pre-commit downloads nothing.
repos:
  - repo: local
    hooks:
      - id: ruff-check
        name: ruff check
        entry: .venv/bin/ruff check --force-exclude
        language: system
        types_or: [python, pyi]
      - id: ruff-format
        name: ruff format
        entry: .venv/bin/ruff format --force-exclude
        language: system
        types_or: [python, pyi]
      - id: mypy
        name: mypy (the files of pyproject's [tool.mypy])
        entry: .venv/bin/mypy
        language: system
        types_or: [python, pyi]
        pass_filenames: false
