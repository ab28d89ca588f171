<?xml version="1.0"?>
<!-- PROTOCOL_VERSION (id 300), as the MAVLink minimal message set defines its fields (the
     layout is the protocol's; these descriptions are skylamp's). pymavlink 2.4.50 bundles no
     dialect with it, so bridge/protocol_version.py has pymavlink's own generator build a
     one-message dialect from this file. -->
<mavlink>
  <version>3</version>
  <dialect>0</dialect>
  <messages>
    <message id="300" name="PROTOCOL_VERSION">
      <description>The MAVLink versions a node speaks, for the version handshake.</description>
      <field type="uint16_t" name="version">The version in use, times 100 (MAVLink 2: 200).</field>
      <field type="uint16_t" name="min_version">The lowest version it speaks, times 100.</field>
      <field type="uint16_t" name="max_version">The highest version it speaks, times 100.</field>
      <field type="uint8_t[8]" name="spec_version_hash">First 8 bytes of the message definitions' git hash (0: unknown).</field>
      <field type="uint8_t[8]" name="library_version_hash">First 8 bytes of the MAVLink library's git hash (0: unknown).</field>
    </message>
  </messages>
</mavlink>
