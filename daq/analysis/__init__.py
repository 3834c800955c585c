"""daq.analysis"""
