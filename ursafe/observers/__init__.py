"""ursafe.observers"""
