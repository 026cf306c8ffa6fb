"""Services of the pipeline, one OS process each."""
