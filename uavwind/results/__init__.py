"""What a flight or a sweep leaves: output variables, the dataset, its store, metrics, figures."""
