"""daq.mapping"""
