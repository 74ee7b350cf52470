"""adt.gp_training"""
