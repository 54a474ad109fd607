"""pajax.search"""
