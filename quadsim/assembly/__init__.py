"""Assembly: a Scenario → the frozen run specification (:mod:`.spec`) and the run's objects (:mod:`.build`)."""
