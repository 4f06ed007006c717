"""The hardware side: QTM RT server, robot command endpoint, lab runner and the dry-run."""
