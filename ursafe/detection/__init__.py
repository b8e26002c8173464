"""ursafe.detection"""
