"""daq.report"""
