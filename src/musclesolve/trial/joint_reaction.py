"""The joint-reaction task: an OpenSim AnalyzeTool setup with JointReaction analyses.

The computation is :func:`musclesolve.contact.run_joint_reaction_analyses` (every JointReaction
analysis of the setup); this module gives its result the
:class:`~musclesolve.trial.results.TaskResult` shape: OpenSim's files
``<tool>_<analysis>_ReactionLoads.sto`` (``JointReaction::printResults``: the tool's name, the
analysis' name, default ``JointReaction``), one table per analysis, a summary.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

__all__ = ["JointReactionTaskResult"]


@dataclasses.dataclass(frozen=True, eq=False)
class JointReactionTaskResult:
    """The joint-reaction task's :class:`~musclesolve.trial.results.TaskResult`.

    Attributes
    ----------
    name
        The trial's (the AnalyzeTool's) name.
    run
        A :class:`musclesolve.contact.JointReactionRun`: analysis name → its
        :class:`~musclesolve.contact.JointReactionResult` and OpenSim's file name.
    """

    name: str
    run: Any

    supported_formats: ClassVar[tuple[str, ...]] = ("sto", "csv", "parquet", "summary")

    @property
    def n_frames(self) -> int:
        """Frames of reaction loads (the largest analysis)."""
        sizes = [int(np.asarray(r.time).size) for r in self.run.results.values()]
        return max(sizes, default=0)

    @property
    def n_frames_not_optimal(self) -> int:
        """0: the joint reactions have no optimiser."""
        return 0

    @property
    def sto_names(self) -> dict[str, str]:
        """Analysis name → OpenSim's file name of its reaction loads."""
        return dict(self.run.file_names)

    def labelled_tables(self) -> dict[str, Any]:
        """:meth:`tables` as :class:`~musclesolve.table.Table` objects (no pandas)."""
        from musclesolve.table import Table

        out = {}
        several = len(self.run.results) > 1
        for k, r in self.run.results.items():
            t = Table.from_matrix(np.asarray(r.time, float), "time_s", r.labels, r.data)
            out[f"joint_reactions_{k}" if several else "joint_reactions"] = t
        return out

    def tables(self) -> dict[str, Any]:
        """``joint_reactions`` (one analysis) or ``joint_reactions_<analysis>`` (several):
        every reaction (``time_s`` index, OpenSim's labels)."""
        return {k: t.to_pandas() for k, t in self.labelled_tables().items()}

    def summary_text(self) -> str:
        """One line per analysis: frames, reactions and the largest resultant force."""
        return f"# {self.name}\n\n{self.run.summary_text()}\n"

    def write(self, folder: str | os.PathLike[str], *, formats: Any = None) -> list[Path]:
        """Write every analysis' reaction loads (.sto, OpenSim's layout), the tables and the
        summary, atomically."""
        from musclesolve.io.joint_reaction import write_joint_reactions
        from musclesolve.io.results import check_safe_name, write_task_outputs

        for k in self.run.results:
            check_safe_name(k, "JointReaction analysis name")

        def writer(result: Any) -> Any:
            return lambda path: write_joint_reactions(path, result)

        return write_task_outputs(
            folder,
            self.name,
            task="joint-reaction",
            formats=formats,
            supported=self.supported_formats,
            sto_files={self.run.file_names[k]: writer(r) for k, r in self.run.results.items()},
            tables=self.labelled_tables,
            summary=self.summary_text,
        )
