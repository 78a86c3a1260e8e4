"""placeholder"""
import click
@click.command()
def fmt() -> int:
    return 0
