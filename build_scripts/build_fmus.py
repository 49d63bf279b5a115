"""Build every component FMU into fmus/ (same as `quadload build --fmus-only`).

    python build_scripts/build_fmus.py [--force]
"""
import sys

from quadload.build import BuildError, build_fmus

if __name__ == "__main__":
    try:
        for name, path in build_fmus(force="--force" in sys.argv[1:]).items():
            print(f"{name}: {path}")
    except BuildError as exc:
        sys.exit(f"build_fmus: {exc}")
