"""The model-structure study (issue 15): which combination of model options reproduces the paper.

For every structure (a choice per option of :mod:`racecar_sim_ros.model.structure`), the free
parameters Table 1 does not give are calibrated on a chosen subset of the published figures
(default: the 0 -> 40 km/h optimum i12 and its time) and the other figures are predicted: the
100 m optimum and its margins (time lost at i12 = 3.0 and 5.0), Table A1's ranking (Spearman),
the kept set and Figure 6's speed band. The structures are ranked by prediction error.

* :mod:`.structures` -- :class:`Structure`, :func:`enumerate_structures` (every combination of the
  chosen options), :func:`structures_from_file` (a YAML list), :func:`car_structure`;
* :mod:`.figures` -- the published figures (:func:`figure_specs`, tolerances) and :func:`evaluate`;
* :mod:`.fit` -- :func:`fit_structure`: bounded least squares from a few starts;
* :mod:`.study` -- :func:`run_study` on an executor, :class:`StudyResult` (CSV / Markdown / JSON);
* :mod:`.readme` -- the comparison table (docs/model_study.md) of one structure with the paper.

``racecar_sim model-study`` runs it (cli/model_study.py); plots in plots/model_study.py.
"""
from racecar_sim_ros.analysis.model_study.figures import (FigureSettings, FigureSpec, evaluate, figure_specs,
                                                          parse_fit)
from racecar_sim_ros.analysis.model_study.fit import FitResult, FitSettings, fit_structure
from racecar_sim_ros.analysis.model_study.readme import BEGIN, END, comparison_table, readme_block, replace_block
from racecar_sim_ros.analysis.model_study.structures import (TODAY, Structure, StudyError, car_structure,
                                                             enumerate_structures, make_structure, parse_options,
                                                             structures_from_file)
from racecar_sim_ros.analysis.model_study.study import StudyResult, StudyRow, run_study, study_task

__all__ = ["BEGIN", "END", "FigureSettings", "FigureSpec", "FitResult", "FitSettings", "Structure", "StudyError",
           "StudyResult", "StudyRow", "TODAY", "car_structure", "comparison_table", "enumerate_structures",
           "evaluate", "figure_specs", "fit_structure", "make_structure", "parse_fit", "parse_options",
           "readme_block", "replace_block", "run_study", "structures_from_file", "study_task"]
