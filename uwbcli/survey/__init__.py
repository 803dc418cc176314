"""survey: anchor positions from anchor-anchor ranges and walks (`uwb survey`). :func:`read_inputs`
(``inputs.py``), :func:`survey` + :class:`SurveyOptions` (``run.py``), the stacked walk (``walk.py``); the
numerics in :mod:`uwbcli.algorithms.survey`. See docs/survey.md."""

from uwbcli.survey.inputs import SurveyInputs, parse_assignment, read_inputs
from uwbcli.survey.run import SurveyOptions, SurveyResult, survey

__all__ = ["SurveyInputs", "SurveyOptions", "SurveyResult", "parse_assignment", "read_inputs", "survey"]
