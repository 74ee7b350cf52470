"""adt.pipeline"""
