"""daq.agent"""
