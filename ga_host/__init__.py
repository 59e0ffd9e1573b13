"""The host: the paper's GA, evaluators, run directories, analyses, and the ``rover`` CLI."""
