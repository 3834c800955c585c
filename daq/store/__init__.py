"""daq.store"""
