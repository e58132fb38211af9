"""The project's statistics, a foundation every layer may use: descriptive statistics (describe),
paired comparisons and their intervals (comparisons), and the tests behind every word (verdicts)."""
