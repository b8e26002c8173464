"""ursafe.validation"""
