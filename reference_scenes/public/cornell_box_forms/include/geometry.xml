<scene version="3.0.0">
    <include filename="light.xml"/>

    <shape type="serialized" id="floor">
        <string name="filename" value="meshes/floor.serialized"/>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="ceiling">
        <transform name="to_world">
            <rotate x="1" angle="90"/>
            <translate value="0.0, 1.0, 0.0"/>
        </transform>
        <ref id="white"/>
    </shape>
    <shape type="obj" id="back">
        <string name="filename" value="meshes/back.obj"/>
        <ref id="white"/>
    </shape>
    <shape type="rectangle" id="green-wall">
        <transform name="to_world">
            <rotate y="1" angle="-90"/>
            <translate value="1.0, 0.0, 0.0"/>
        </transform>
        <ref id="green"/>
    </shape>
    <shape type="rectangle" id="red-wall">
        <transform name="to_world">
            <rotate y="1" angle="90"/>
            <translate value="-1.0, 0.0, 0.0"/>
        </transform>
        <ref id="red"/>
    </shape>
    <!-- unnamed shapes with nested, unnamed BSDFs: their materials are named after the mesh files -->
    <shape type="ply">
        <string name="filename" value="meshes/smallbox.ply"/>
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/>
        </bsdf>
    </shape>
    <shape type="obj">
        <string name="filename" value="meshes/largebox.obj"/>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.885809, 0.698859, 0.666422"/>
            </bsdf>
        </bsdf>
    </shape>
</scene>
