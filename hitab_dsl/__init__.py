"""hitab_dsl"""
