"""pajax.problems"""
