"""What a person looks at.

The live dashboard and its views of a run or of a link; the figures and ``report.html`` of a
finished run.
"""
