"""The run folder: XDMF, CSVs, figures, the design report, checkpoint, progress and the run's
stated errors."""
