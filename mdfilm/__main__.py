from mdfilm.cli.main import main

main()
