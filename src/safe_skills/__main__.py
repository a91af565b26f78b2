"""``python -m safe_skills`` is the same as the ``safe-skills`` command."""

from safe_skills.cli import main

main()
