"""Placeholder; replaced by the click front end."""
def main():
    print("mdfilm")
