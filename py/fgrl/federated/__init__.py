"""Federated growing aggregation (paper section 3.2): strategies and their arithmetic."""
