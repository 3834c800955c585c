"""`python -m daq.cli` runs the `daq` command line."""

from daq.cli import main

if __name__ == "__main__":
    main()
