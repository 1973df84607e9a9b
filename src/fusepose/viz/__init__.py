"""What a person sees of an experiment: the paper's tables (Markdown, CSV, terminal), its figures
(PNG) and the report folder that holds them (:func:`write_report`)."""

from fusepose.viz.plots import (
    bone_angles,
    plot_bone_angles,
    plot_bone_lengths,
    plot_joint_improvements,
    plot_skeletons,
)
from fusepose.viz.report import save_figure, write_report, write_text
from fusepose.viz.tables import (
    Table,
    all_tables,
    format_change,
    print_tables,
    rich_table,
    summary_table,
    table1,
    table3,
    table5,
    tables_markdown,
)

__all__ = [
    "Table",
    "all_tables",
    "bone_angles",
    "format_change",
    "plot_bone_angles",
    "plot_bone_lengths",
    "plot_joint_improvements",
    "plot_skeletons",
    "print_tables",
    "rich_table",
    "save_figure",
    "summary_table",
    "table1",
    "table3",
    "table5",
    "tables_markdown",
    "write_report",
    "write_text",
]
