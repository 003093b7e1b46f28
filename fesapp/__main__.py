from fesapp.cli import main

if __name__ == "__main__":  # the real-time process is spawned: it imports this module too
    raise SystemExit(main())
