"""pajax.beliefs"""
