"""What runs yield: metrics and the tracked verdict, the run record
(``SimulationResult``), its figures and the sweep result tables on disk."""
