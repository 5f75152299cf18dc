"""twolink_analysis: from bags to metrics, plots and reports."""
