"""ursafe.trajectory"""
