"""Learning the policies from flight data: flights, references, the learner, report, cache, oracle."""
