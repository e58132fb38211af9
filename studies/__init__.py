"""One folder per study: its script (`python -m studies.<name>`), a README with the question, the
rule fixed in advance and the verdict, and its small records."""
