"""Downstream evaluation shared by every method: clusterability, anomaly detection, classification."""
