"""placeholder"""
import click
@click.command()
def render() -> int:
    return 0
