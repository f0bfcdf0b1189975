"""``hapticnav energy RUN_DIR``: the energy report of a run folder and its verdict.

Exit codes: 0, the run completed and every block passed its passivity check; 1, the run did
not complete (``metrics.json`` status ``failed``, ``diverged``, ``interrupted``, ...: the
report covers what was logged and says so); 2, the folder cannot be analysed (missing, empty
or truncated files, a block of the scenario without its signals, non-finite values in the
logs of a completed run), with one line naming what; 3, the run completed and some block is
not passive.
"""

from pathlib import Path

from hapticnav.energy.run_folder import RunFolderError, read_status

#: What a run folder must hold for the energy report.
REQUIRED_FILES = ("logs.npz", "scenario.yaml", "metrics.json")


def energy_command(run_dir, *, plots: bool = True, echo=print) -> int:
    """Writes the energy report into ``run_dir``, prints its summary; returns the exit code.

    Raises :class:`hapticnav.energy.run_folder.RunFolderError` (a ``ConfigError``: the CLI
    prints it as one line and exits 2) for a folder that cannot be analysed.
    """
    from hapticnav.energy import exit_code, run_energy_report, summary_text

    run_dir = Path(run_dir)
    for name in REQUIRED_FILES:
        if not (run_dir / name).is_file():
            raise RunFolderError(
                f"RUN_DIR: got {str(run_dir)!r} (no {name}); allowed: a run folder written by "
                "'hapticnav simulate', with " + ", ".join(REQUIRED_FILES)
            )
    status = read_status(run_dir)
    report = run_energy_report(run_dir, plots=plots, status=status)
    echo(summary_text(report), end="")
    echo(f"wrote {run_dir / 'energy.json'}")
    return exit_code(report)


__all__ = ["REQUIRED_FILES", "energy_command"]
