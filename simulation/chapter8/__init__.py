"""The chapter-8 experiment: the indoor and outdoor runs, their reproduction, the scoring."""
