"""ursafe.estimation"""
