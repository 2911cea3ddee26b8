"""Report: tables beside the paper's figures, plots, the self-contained HTML."""
