"""Reading a run and showing it: bags, metrics/plots/table, the report page, the video, the live view (docs/report.md)."""
