"""The service: FastAPI app, settings, plan store, pictures and the command line."""
