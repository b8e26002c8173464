"""ursafe.model"""
