"""placeholder"""


def run_fig6(out):
    print("fig6: not yet")
