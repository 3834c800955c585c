"""daq.campaign"""
