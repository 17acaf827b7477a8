"""Reports: tables of saved fits and analyses, and figures (:mod:`etid.report.figures`)."""
