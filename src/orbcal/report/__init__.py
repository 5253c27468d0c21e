"""Figures and the self-contained HTML report (no mathematics here: only formatting).

- :func:`write_report` (:mod:`orbcal.report.html`): ``out_dir/report.html`` and its PNGs;
- :mod:`orbcal.report.figures`: the paper's Figs. 1 and 2, normalised errors;
- :mod:`orbcal.report.figures_loop`: Figs. 3 and 4 (rate in slew and hold), attitude errors;
- :mod:`orbcal.report.tables`: truth vs estimate ± 1σ, closed-loop metrics, specs, data;
- :mod:`orbcal.report.extract`: the adapters from results, datasets and runs.
"""

from orbcal.report.html import FIGURE_FILES, build_figures, render_report, write_report

__all__ = ["FIGURE_FILES", "build_figures", "render_report", "write_report"]
