"""placeholder"""
import click
@click.command("compile")
def compile_library() -> int:
    return 0
