"""ursafe.processing"""
