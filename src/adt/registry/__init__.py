"""adt.registry"""
