"""Speed comparisons that print ratios measured in one run (not part of the test suite)."""
