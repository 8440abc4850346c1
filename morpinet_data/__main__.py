"""``python -m morpinet_data``: the same command line as ``morpinet-data``."""

from morpinet_data.cli.app import main

if __name__ == "__main__":
    main()
