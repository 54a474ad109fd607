"""pajax.tasks"""
