"""ursafe.experiment"""
