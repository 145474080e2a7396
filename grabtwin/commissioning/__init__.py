"""Commissioning: the report the commissioning engineer hands over
(``grabtwin report``, grabtwin.commissioning.report.write_report)."""

from grabtwin.commissioning.report import ReportInputError, ReportResult, build_report, write_report

__all__ = ["ReportInputError", "ReportResult", "build_report", "write_report"]
