"""adt.controller"""
