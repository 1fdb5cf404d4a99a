"""The campaign's computing stages (ingest, calibrate, fit, project), free of file writing."""
