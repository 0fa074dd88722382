"""``python -m noisy_agents``: the ``noisy-agents`` command."""

from noisy_agents.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
