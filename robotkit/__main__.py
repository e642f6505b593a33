from robotkit.cli import main

main()
