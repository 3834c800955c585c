"""daq.localization"""
